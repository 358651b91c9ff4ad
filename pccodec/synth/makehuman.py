"""The MakeHuman body: mesh, 163-bone rig and skin weights, retargeted from a BVH clip.

Retargeting transfers rotations relative to each rig's rest pose. For a mapped group of
MakeHuman bones, the world rotation is G_j(t) @ A, where G_j(t) is the BVH joint's global
rotation (the delta from the BVH rest pose, whose rotations are all zero) and A is the
smallest rotation taking the group's MakeHuman rest direction onto the BVH rest direction of
the same segment. Unmapped bones (fingers, face, clavicles...) follow their parent rigidly.

Bones are grouped so that every bone of the 20-joint model lies inside one rigid group: that
keeps ground-truth bone lengths exactly constant (see docs/ground-truth-sequences.md).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..motion.skeleton_model import JOINT_NAMES
from .bvh import BvhClip, sample_clip
from .geometry import align_rotation

# (MakeHuman bones driven together, BVH joint whose global rotation drives them,
#  BVH joint the segment points to (None: no alignment), MakeHuman direction from, to).
# Points are "bone:head" / "bone:tail". Entries with {b} (bone side L/R), {Side} (Left/Right),
# {S} (L/R) or {s} (l/r) stand for both sides; the BVH names are those of the CMU clips.
_RETARGET = (
    ("root spine05 spine04 spine03", "Hips", None, None, None),
    ("pelvis.{b}", "Hips", None, None, None),
    ("spine02 spine01", "Chest2", "Neck", "spine02:head", "spine01:tail"),
    ("neck01 neck02 neck03 head", "Neck", "Head_End", "neck01:head", "head:tail"),
    ("upperarm01.{b} upperarm02.{b}", "{Side}Shoulder", "{Side}Elbow",
     "upperarm01.{b}:head", "upperarm02.{b}:tail"),
    ("lowerarm01.{b} lowerarm02.{b}", "{Side}Elbow", "{Side}Wrist",
     "lowerarm01.{b}:head", "lowerarm02.{b}:tail"),
    ("wrist.{b}", "{s}hand", "{S}Fingers", "wrist.{b}:head", "finger3-1.{b}:head"),
    ("upperleg01.{b} upperleg02.{b}", "{Side}Hip", "{Side}Knee",
     "upperleg01.{b}:head", "upperleg02.{b}:tail"),
    ("lowerleg01.{b} lowerleg02.{b}", "{Side}Knee", "{Side}Ankle",
     "lowerleg01.{b}:head", "lowerleg02.{b}:tail"),
    ("foot.{b}", "{Side}Ankle", "{Side}Toe", "foot.{b}:head", "toe3-1.{b}:head"),
    ("toe*.{b}", "{Side}Toe", "{Side}Toe_End", "toe3-1.{b}:head", "toe3-3.{b}:tail"),
)

# Ground-truth joints of the 20-joint model as points of the MakeHuman rig. Each point is a
# bone end, or the midpoint of a bone ("bone:mid"); it moves with the named bone. The torso
# bends only at Spine: the lower back moves with the pelvis, so Waist-Spine stays rigid.
JOINT_POINTS: dict[str, str] = {
    "CShoulder": "neck01:head", "Head": "head:mid", "Spine": "spine02:head",
    "Waist": "root:waist",
    "LShoulder": "upperarm01.L:head", "LElbow": "lowerarm01.L:head", "LWrist": "wrist.L:head",
    "LHand": "finger3-1.L:head",
    "RShoulder": "upperarm01.R:head", "RElbow": "lowerarm01.R:head", "RWrist": "wrist.R:head",
    "RHand": "finger3-1.R:head",
    "LHip": "upperleg01.L:head", "LKnee": "lowerleg01.L:head", "LAnkle": "foot.L:head",
    "LFoot": "toe3-1.L:head",
    "RHip": "upperleg01.R:head", "RKnee": "lowerleg01.R:head", "RAnkle": "foot.R:head",
    "RFoot": "toe3-1.R:head",
}

# Colour regions by each vertex's dominant bone name; bones matching no prefix are skin.
REGION_NAMES = ("skin", "shirt", "trousers", "shoes")
_REGION_PREFIXES = (
    (("foot", "toe"), 3),
    (("upperleg", "lowerleg", "pelvis", "root"), 2),
    (("spine", "breast", "clavicle", "shoulder", "upperarm"), 1),
)


@dataclass
class MakeHumanBody:
    """The body mesh (metres, y up, facing +z) and its rig, bones in parent-first order."""

    vertices: np.ndarray        # V×3 rest positions of the body vertices
    faces: np.ndarray           # T×3 triangles of the body group
    bone_names: tuple[str, ...]
    bone_parents: np.ndarray    # B, -1 for the root
    heads: np.ndarray           # B×3 rest positions of the bone heads
    tails: np.ndarray           # B×3
    weights: np.ndarray         # V×B skin weights, rows sum to 1
    regions: np.ndarray         # V region index into REGION_NAMES

    def bone(self, name: str) -> int:
        try:
            return self.bone_names.index(name)
        except ValueError:
            raise InputError(f"MakeHuman rig has no bone {name!r}") from None

    def point(self, spec: str) -> tuple[int, np.ndarray]:
        """Bone index and rest position of "bone:head|tail|mid", or "root:waist"."""
        name, end = spec.split(":")
        b = self.bone(name)
        if end == "head":
            return b, self.heads[b]
        if end == "tail":
            return b, self.tails[b]
        if end == "waist":
            # The hip-joint midpoint is ~9 cm from the nearest skin; the sacrum region,
            # 3 cm up and 3 cm back, is a better pelvis centre (~6 cm from the skin).
            hips = [self.heads[self.bone(f"upperleg01.{s}")] for s in "LR"]
            return b, 0.5 * (hips[0] + hips[1]) + np.array([0.0, 0.03, -0.03])
        return b, 0.5 * (self.heads[b] + self.tails[b])


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Raw `v` lines (original indexing) and the triangulated faces of the `body` group."""
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    group = ""
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise InputError(f"{path}: cannot read OBJ: {e}") from None
    try:
        for line in lines:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("g "):
                group = line[2:].strip()
            elif line.startswith("f ") and group == "body":
                idx = [int(w.split("/")[0]) - 1 for w in line.split()[1:]]
                faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    except (ValueError, IndexError):
        raise InputError(f"{path}: malformed OBJ line {line!r}") from None
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.size == 0:
        raise InputError(f"{path}: OBJ has no vertices or no 'body' faces")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(f"{path}: OBJ face refers to a missing vertex")
    return v, f


def load_makehuman(directory: str | Path, height_m: float = 1.75) -> MakeHumanBody:
    """Load base.obj, default.mhskel and default_weights.mhw; scale the body to `height_m`."""
    d = Path(directory)
    raw_v, faces = _read_obj(d / "base.obj")
    try:
        skel = json.loads((d / "default.mhskel").read_text())
        wfile = json.loads((d / "default_weights.mhw").read_text())["weights"]
        bones = skel["bones"]
        joints = {k: raw_v[np.asarray(v, dtype=np.int64)].mean(axis=0)
                  for k, v in skel["joints"].items()}
    except (OSError, ValueError, KeyError, IndexError, TypeError) as e:
        raise InputError(f"{d}: cannot read the MakeHuman rig: {e!r}") from None

    # Parent-first order: walk the tree from the root, children in name order.
    children: dict[str | None, list[str]] = {}
    for name in sorted(bones):
        children.setdefault(bones[name]["parent"], []).append(name)
    order: list[str] = []
    todo = list(reversed(children.get(None, [])))
    while todo:
        name = todo.pop()
        order.append(name)
        todo.extend(reversed(children.get(name, [])))
    if len(order) != len(bones):
        raise InputError(f"{d}: the MakeHuman rig is not one tree")
    index = {n: i for i, n in enumerate(order)}
    parents = np.array([index[bones[n]["parent"]] if bones[n]["parent"] else -1 for n in order])
    try:
        heads = np.array([joints[bones[n]["head"]] for n in order])
        tails = np.array([joints[bones[n]["tail"]] for n in order])
    except KeyError as e:
        raise InputError(f"{d}: bone end {e} has no joint in default.mhskel") from None

    used = np.unique(faces)
    nv = int(used.max()) + 1          # body vertices come first in base.obj
    w = np.zeros((nv, len(order)))
    for name in sorted(wfile):
        if name not in index:
            continue
        arr = np.asarray(wfile[name], dtype=np.float64).reshape(-1, 2)
        vi = arr[:, 0].astype(np.int64)
        keep = vi < nv
        w[vi[keep], index[name]] += arr[keep, 1]
    tot = w.sum(axis=1)
    if np.any(tot[used] <= 0):
        raise InputError(f"{d}: some body vertices have no skin weight")
    tot[tot <= 0] = 1.0
    w /= tot[:, None]

    body_v = raw_v[:nv]
    lo, hi = body_v[used, 1].min(), body_v[used, 1].max()
    scale = height_m / (hi - lo)
    # Feet on y = 0, body centred on x = z = 0 in the rest pose.
    shift = np.array([0.0, -lo, 0.0])
    regions = np.zeros(nv, dtype=np.int64)
    dominant = np.argmax(w, axis=1)
    for prefixes, region in reversed(_REGION_PREFIXES):
        mask = np.array([order[b].startswith(prefixes) for b in range(len(order))])
        regions[mask[dominant]] = region
    return MakeHumanBody((body_v + shift) * scale, faces, tuple(order), parents,
                         (heads + shift) * scale, (tails + shift) * scale, w, regions)


def _sides(entry: tuple) -> list[tuple]:
    """The entry once, or once per side when it has side placeholders."""
    if "{b}" not in entry[0]:
        return [entry]
    return [tuple(None if e is None else e.format(b=b, Side=side, S=b, s=b.lower())
                  for e in entry) for b, side in (("L", "Left"), ("R", "Right"))]


def _groups(body: MakeHumanBody, clip: BvhClip) -> list[tuple[list[int], int, np.ndarray]]:
    """(bone indices, BVH joint index, alignment rotation A) for each retargeted group."""
    rest = clip.rest_positions()
    out = []
    for entry in _RETARGET:
        for bones, joint, target, p_from, p_to in _sides(entry):
            idx = []
            for n in bones.split():
                if "*" in n:
                    pre, suf = n.split("*")
                    idx += [i for i, b in enumerate(body.bone_names)
                            if b.startswith(pre) and b.endswith(suf)]
                else:
                    idx.append(body.bone(n))
            j = clip.index(joint)
            if target is None:
                a = np.eye(3)
            else:
                mh_dir = body.point(p_to)[1] - body.point(p_from)[1]
                a = align_rotation(mh_dir, rest[clip.index(target)] - rest[j])
            out.append((idx, j, a))
    return out


def leg_length(body: MakeHumanBody, side: str = "L") -> float:
    """Hip to knee to ankle, in metres."""
    hip = body.point(f"upperleg01.{side}:head")[1]
    knee = body.point(f"lowerleg01.{side}:head")[1]
    ankle = body.point(f"foot.{side}:head")[1]
    return float(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))


def bvh_leg_length(clip: BvhClip, side: str = "Left") -> float:
    rest = clip.rest_positions()
    hip, knee, ankle = (rest[clip.index(side + n)] for n in ("Hip", "Knee", "Ankle"))
    return float(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))


def retarget(body: MakeHumanBody, clip: BvhClip, times: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Bone transforms x -> R @ (x - head) + head' per frame: R (T×B×3×3), head' (T×B×3)."""
    g_rot, g_pos = sample_clip(clip, times)
    nt, nb = len(times), len(body.bone_names)
    driven: dict[int, tuple[int, np.ndarray]] = {}
    for idx, j, a in _groups(body, clip):
        for b in idx:
            driven[b] = (j, a)
    # The root pivots about the MakeHuman point that sits where the BVH Hips joint sits
    # relative to the hip joints; BVH translation is scaled by the leg-length ratio.
    s = leg_length(body) / bvh_leg_length(clip)
    rest = clip.rest_positions()
    hips_mid_bvh = 0.5 * (rest[clip.index("LeftHip")] + rest[clip.index("RightHip")])
    hips_mid_mh = 0.5 * (body.point("upperleg01.L:head")[1] + body.point("upperleg01.R:head")[1])
    pivot = hips_mid_mh + s * (rest[clip.index("Hips")] - hips_mid_bvh)
    hips = clip.index("Hips")

    rot = np.empty((nt, nb, 3, 3))
    head_p = np.empty((nt, nb, 3))
    for b in range(nb):
        p = body.bone_parents[b]
        if b in driven:
            j, a = driven[b]
            rot[:, b] = g_rot[:, j] @ a
        else:
            rot[:, b] = rot[:, p]
        if p < 0:
            root_r = g_rot[:, hips]
            head_p[:, b] = (root_r @ (body.heads[b] - pivot)) + pivot + s * g_pos[:, hips]
        else:
            head_p[:, b] = rot[:, p] @ (body.heads[b] - body.heads[p]) + head_p[:, p]
    return rot, head_p


def skin_vertices(body: MakeHumanBody, rot: np.ndarray, head_p: np.ndarray) -> np.ndarray:
    """Linear-blend skinning of the body vertices for one frame (rot B×3×3, head_p B×3)."""
    # Blend the affine maps (12 numbers per bone), then apply one map per vertex.
    trans = head_p - np.einsum("bij,bj->bi", rot, body.heads)
    aff = np.concatenate([rot.reshape(-1, 9), trans], axis=1)
    blended = body.weights @ aff
    m = blended[:, :9].reshape(-1, 3, 3)
    return np.einsum("vij,vj->vi", m, body.vertices) + blended[:, 9:]


def joints20(body: MakeHumanBody, rot: np.ndarray, head_p: np.ndarray) -> np.ndarray:
    """The 20 ground-truth joints (T×20×3) from the posed rig."""
    out = np.empty((rot.shape[0], len(JOINT_NAMES), 3))
    for k, name in enumerate(JOINT_NAMES):
        b, rest = body.point(JOINT_POINTS[name])
        out[:, k] = rot[:, b] @ (rest - body.heads[b]) + head_p[:, b]
    return out

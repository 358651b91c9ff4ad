"""A skinned, animated glTF character (e.g. CesiumMan): skin, animation and texture, read directly.

pygltflib gives the JSON structure; accessors, the skin's inverse bind matrices and the
animation samplers are decoded here. Skinning follows the glTF rule: a vertex goes through
sum_k w_k * (global(joint_k) @ inverse_bind_k); the mesh node's own transform is ignored.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..motion.skeleton_model import JOINT_NAMES
from .surface import front_back

_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_MAX_ACCESSOR = 50_000_000

# CesiumMan's joints for the 20-joint model: (carrier node, rest point). The joint is a point
# carried rigidly by the carrier; None means the carrier's origin, otherwise a weighted sum
# of rest-pose anchors: node origins, "centroid:NODE", the rest centroid of the vertices
# that NODE drives most, or "tip:NODE", the one of the vertices NODE or a node below it drives
# most that is farthest from NODE's origin (a fingertip, the toes' tip). This rig has no hand,
# ball-of-foot or head-centre joint. The torso joints mean what
# MakeHuman's do (makehuman.JOINT_POINTS), so that errors against either ground truth measure
# the same thing (the rig's proportions are odd: hip joints 2 cm above the crotch, MakeHuman's
# 12 cm; a head 21 % of the height, MakeHuman's 13 %):
# - Waist: where the legs branch off the torso (the STC model's degree-3 joint), the origin of
#   Skeleton_torso_joint_1, the node both leg chains hang from; 6.5 cm above the hip joints.
#   MakeHuman's Waist is level with its node where the pelvis bones branch off the spine
#   (0.5 cm above it, 3 cm behind), 3 cm above its hip joints. (It was Skeleton_torso_joint_2,
#   a lumbar joint 21 cm above the hip joints.)
# - Spine: the one torso joint between pelvis and chest, Skeleton_torso_joint_2, 68 % of the
#   way from CShoulder to Waist (MakeHuman's spine02 head: 60 %). (It was half way from
#   there to torso_joint_3 at shoulder height: 41 % of the way to the new Waist.)
# - Head: the skull's centre, the centroid of the vertices Skeleton_neck_joint_2 drives most,
#   47 % of the way from the skull base (neck_joint_2's origin) to the crown, as MakeHuman's
#   head-bone midpoint is (47 %). (It was 30 % of the way to that centroid, 14 % of the way to
#   the crown, to keep it nearer the skin: the box head's centre is 13 cm from its skin.)
#   Carried by neck_joint_1, like CShoulder, so the Head-CShoulder bone stays rigid.
# - Depth: MakeHuman's torso joints lie toward the back, as a spine and a skull's centre do.
#   On a line front to back through each, in its rest mesh, they are 0.25-0.33 of the way from
#   the back skin to the front (_FROM_BACK); the rig's lie in the middle, 0.48-0.58. Each is
#   moved back along that line, in the rest pose, to MakeHuman's fraction: Head 6.7 cm, Spine
#   6.0, Waist 4.9 and CShoulder 3.1 (at 1.75 m). Spine, now off the lumbar joint, is carried
#   by the pelvis, as MakeHuman's lower back is, which keeps Waist-Spine rigid.
# The limb ends mean what MakeHuman's do too, as a fraction of the way from the wrist (ankle) to
# the farthest fingertip (toe tip): MakeHuman's Hand, the middle finger's knuckle, is 0.544 of
# the way; its Foot, the middle toe's root (the ball of the foot), 0.709.
# - Hand: 0.544 of the way from arm_joint_L__2_ to its fingertip, carried by the hand. (It was
#   the hand vertices' centroid, 0.36 of the way: 3.3 cm short.)
# - Foot: 0.709 of the way from leg_joint_L_3 to the toes' tip, carried by leg_joint_L_3 as
#   MakeHuman's toe root is by its foot bone (so the Ankle-Foot bone stays rigid). (It was
#   leg_joint_L_5's origin, the forefoot's hinge, mid-foot: 0.41 of the way from heel to toe,
#   where MakeHuman's ball of the foot is at 0.77; 10 cm behind it.)
_HAND, _FOOT = 0.544, 0.709
_FROM_BACK = {"Head": 0.265, "CShoulder": 0.331, "Spine": 0.252, "Waist": 0.273}
_Anchors = tuple[tuple[float, str], ...]
CESIUMMAN_JOINTS: dict[str, tuple[str, _Anchors | None]] = {
    "CShoulder": ("Skeleton_neck_joint_1", None),
    "Head": ("Skeleton_neck_joint_1", ((1.0, "centroid:Skeleton_neck_joint_2"),)),
    "Spine": ("Skeleton_torso_joint_1", ((1.0, "Skeleton_torso_joint_2"),)),
    "Waist": ("Skeleton_torso_joint_1", None),
    "LShoulder": ("Skeleton_arm_joint_L__4_", None),
    "LElbow": ("Skeleton_arm_joint_L__3_", None),
    "LWrist": ("Skeleton_arm_joint_L__2_", None),
    "LHand": ("Skeleton_arm_joint_L__2_", ((1 - _HAND, "Skeleton_arm_joint_L__2_"),
                                           (_HAND, "tip:Skeleton_arm_joint_L__2_"))),
    "RShoulder": ("Skeleton_arm_joint_R", None),
    "RElbow": ("Skeleton_arm_joint_R__2_", None),
    "RWrist": ("Skeleton_arm_joint_R__3_", None),
    "RHand": ("Skeleton_arm_joint_R__3_", ((1 - _HAND, "Skeleton_arm_joint_R__3_"),
                                           (_HAND, "tip:Skeleton_arm_joint_R__3_"))),
    "LHip": ("leg_joint_L_1", None), "LKnee": ("leg_joint_L_2", None),
    "LAnkle": ("leg_joint_L_3", None),
    "LFoot": ("leg_joint_L_3", ((1 - _FOOT, "leg_joint_L_3"), (_FOOT, "tip:leg_joint_L_3"))),
    "RHip": ("leg_joint_R_1", None), "RKnee": ("leg_joint_R_2", None),
    "RAnkle": ("leg_joint_R_3", None),
    "RFoot": ("leg_joint_R_3", ((1 - _FOOT, "leg_joint_R_3"), (_FOOT, "tip:leg_joint_R_3"))),
}


@dataclass
class _Channel:
    node: int
    path: str              # translation | rotation | scale
    times: np.ndarray
    values: np.ndarray
    step: bool


@dataclass
class GltfCharacter:
    """Mesh in the skin's bind space, rig nodes, animation channels and texture."""

    vertices: np.ndarray        # V×3 bind-pose positions (mesh space)
    faces: np.ndarray           # T×3
    uv: np.ndarray | None       # V×2 texture coordinates (glTF: origin top-left)
    texture: np.ndarray | None  # H×W×3 uint8
    joint_idx: np.ndarray       # V×4 skin joint slots
    joint_w: np.ndarray         # V×4 weights, rows sum to 1
    skin_joints: tuple[int, ...]   # node index per skin joint slot
    inverse_bind: np.ndarray    # J×4×4
    node_names: tuple[str, ...]
    node_parents: np.ndarray    # N, -1 for scene roots
    node_trs: np.ndarray        # N×10 default translation (3), rotation xyzw (4), scale (3)
    node_matrix: dict[int, np.ndarray]   # nodes given by a fixed matrix instead of TRS
    channels: list[_Channel]
    duration: float
    _rest_points: dict[str, np.ndarray] = field(default_factory=dict)

    def node(self, name: str) -> int:
        try:
            return self.node_names.index(name)
        except ValueError:
            raise InputError(f"glTF has no node named {name!r}") from None

    def global_matrices(self, t: float) -> np.ndarray:
        """World matrix of every node (N×4×4) at time t (seconds, looped over the clip)."""
        if self.duration > 0:
            t = t % self.duration
        trs = self.node_trs.copy()
        slot = {"translation": slice(0, 3), "rotation": slice(3, 7), "scale": slice(7, 10)}
        for ch in self.channels:
            trs[ch.node, slot[ch.path]] = _sample(ch, t)
        n = len(self.node_names)
        out = np.empty((n, 4, 4))
        for i in range(n):   # parents come first (checked on load)
            if i in self.node_matrix:
                local = self.node_matrix[i]
            else:
                local = np.eye(4)
                q = trs[i, 3:7] / np.linalg.norm(trs[i, 3:7])
                local[:3, :3] = Rotation.from_quat(q).as_matrix() * trs[i, 7:10]
                local[:3, 3] = trs[i, 0:3]
            p = self.node_parents[i]
            out[i] = local if p < 0 else out[p] @ local
        return out

    def skin(self, glob: np.ndarray) -> np.ndarray:
        """Skinned vertex positions (V×3) for node matrices `glob`."""
        joint_m = glob[list(self.skin_joints)] @ self.inverse_bind          # J×4×4
        blended = np.einsum("vk,vkij->vij", self.joint_w, joint_m[self.joint_idx])
        return np.einsum("vij,vj->vi", blended[:, :3, :3], self.vertices) + blended[:, :3, 3]

    def joints20(self, glob: np.ndarray) -> np.ndarray:
        """The 20 ground-truth joints (20×3) for node matrices `glob`."""
        out = np.empty((len(JOINT_NAMES), 3))
        for k, name in enumerate(JOINT_NAMES):
            carrier, anchors = CESIUMMAN_JOINTS[name]
            c = self.node(carrier)
            if anchors is None and name not in _FROM_BACK:
                out[k] = glob[c][:3, 3]
                continue
            if name not in self._rest_points:
                # The point in the carrier's local frame, from the rest pose (computed once).
                rest = self.global_matrices_rest()
                point = (rest[c][:3, 3] if anchors is None else
                         sum(w * self._rest_anchor(a, rest) for w, a in anchors))
                if name in _FROM_BACK:
                    back, front = front_back(self.skin(rest), self.faces, point)
                    point = point + [0.0, 0.0, _FROM_BACK[name] * (back + front) - back]
                self._rest_points[name] = np.linalg.solve(rest[c], np.append(point, 1.0))
            out[k] = (glob[c] @ self._rest_points[name])[:3]
        return out

    def _rest_anchor(self, anchor: str, rest: np.ndarray) -> np.ndarray:
        """Rest-pose position (world) of one anchor of a joint spec."""
        kind, _, name = anchor.rpartition(":")
        node = self.node(name)
        if not kind:
            return rest[node][:3, 3]
        if kind == "centroid":
            return self._rest_vertices([node], rest).mean(axis=0)
        if kind == "tip":
            below = [n for n in range(len(self.node_names)) if self._under(n, node)]
            pts = self._rest_vertices([n for n in below if n in self.skin_joints], rest)
            return pts[np.argmax(np.linalg.norm(pts - rest[node][:3, 3], axis=1))]
        raise InputError(f"unknown joint anchor {anchor!r}")

    def _under(self, n: int, node: int) -> bool:
        while n >= 0 and n != node:
            n = int(self.node_parents[n])
        return n == node

    def _rest_vertices(self, nodes: list[int], rest: np.ndarray) -> np.ndarray:
        """Rest-pose positions (world) of the vertices whose strongest influence is in `nodes`."""
        for node in nodes:
            if node not in self.skin_joints:
                raise InputError(f"glTF node {self.node_names[node]!r} is not a skin joint")
        slots = [self.skin_joints.index(node) for node in nodes]
        strongest = self.joint_idx[np.arange(len(self.joint_idx)),
                                   np.argmax(self.joint_w, axis=1)]
        members = np.isin(strongest, slots)
        if not np.any(members):
            names = ", ".join(self.node_names[n] for n in nodes)
            raise InputError(f"glTF joint(s) {names} drive no vertex most")
        bind = rest[list(self.skin_joints)] @ self.inverse_bind
        m = np.einsum("vk,vkij->vij", self.joint_w[members], bind[self.joint_idx[members]])
        return np.einsum("vij,vj->vi", m[:, :3, :3], self.vertices[members]) + m[:, :3, 3]

    def global_matrices_rest(self) -> np.ndarray:
        """Node matrices of the default (unanimated) node transforms."""
        saved, self.channels = self.channels, []
        try:
            return self.global_matrices(0.0)
        finally:
            self.channels = saved

    def colours(self, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Texture colour (N×3 uint8) at barycentric points of triangles `tri` (nearest texel)."""
        if self.texture is None or self.uv is None:
            return np.full((len(tri), 3), 180, dtype=np.uint8)
        uv = np.einsum("nk,nkc->nc", bary, self.uv[self.faces[tri]])
        h, w = self.texture.shape[:2]
        # REPEAT wrapping, as the CesiumMan sampler asks.
        x = np.floor(np.mod(uv[:, 0], 1.0) * w).astype(np.int64) % w
        y = np.floor(np.mod(uv[:, 1], 1.0) * h).astype(np.int64) % h
        return self.texture[y, x]


def _sample(ch: _Channel, t: float) -> np.ndarray:
    times, vals = ch.times, ch.values
    if t <= times[0]:
        return vals[0]
    if t >= times[-1]:
        return vals[-1]
    k = int(np.searchsorted(times, t, side="right")) - 1
    if ch.step:
        return vals[k]
    a = (t - times[k]) / (times[k + 1] - times[k])
    if ch.path != "rotation":
        return vals[k] + a * (vals[k + 1] - vals[k])
    q0, q1 = vals[k], vals[k + 1]
    if np.dot(q0, q1) < 0:      # take the short way round
        q1 = -q1
    r0, r1 = Rotation.from_quat(q0), Rotation.from_quat(q1)
    return (r0 * Rotation.from_rotvec((r0.inv() * r1).as_rotvec() * a)).as_quat()


def _accessor(gltf, blob: bytes, index: int) -> np.ndarray:
    try:
        acc = gltf.accessors[index]
        view = gltf.bufferViews[acc.bufferView]
        dt = np.dtype(_COMPONENTS[acc.componentType])
        width = _WIDTH[acc.type]
    except (IndexError, KeyError, TypeError):
        raise InputError(f"glTF accessor {index} is missing or of an unsupported type") from None
    if not 0 < acc.count <= _MAX_ACCESSOR:
        raise InputError(f"glTF accessor {index} has a bad count {acc.count}")
    elem = dt.itemsize * width
    stride = view.byteStride or elem
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    end = start + stride * (acc.count - 1) + elem
    if stride < elem or end > (view.byteOffset or 0) + view.byteLength or end > len(blob):
        raise InputError(f"glTF accessor {index} runs past its buffer")
    raw = np.frombuffer(blob, dtype=np.uint8, count=end - start, offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(acc.count, elem), strides=(stride, 1))
    out = np.ascontiguousarray(rows).view(dt).reshape(acc.count, width).astype(np.float64)
    if acc.normalized and dt.kind in "iu":
        out /= float(np.iinfo(dt).max)
    return out


def load_gltf(path: str | Path) -> GltfCharacter:
    """Load a .glb with one skinned mesh primitive and (optionally) one animation."""
    import pygltflib
    from PIL import Image

    path = Path(path)
    try:
        gltf = pygltflib.GLTF2().load(str(path))
    except FileNotFoundError:
        raise InputError(f"{path}: no such glTF file") from None
    except Exception as e:   # pygltflib raises assorted errors on malformed files
        raise InputError(f"{path}: cannot read glTF: {e}") from None
    if gltf is None:
        raise InputError(f"{path}: cannot read glTF")
    blob = gltf.binary_blob()
    if blob is None:
        raise InputError(f"{path}: only .glb files with an embedded buffer are supported")
    if not gltf.skins or not gltf.meshes:
        raise InputError(f"{path}: glTF has no skinned mesh")
    prim = gltf.meshes[0].primitives[0]
    att = prim.attributes
    if att.POSITION is None or att.JOINTS_0 is None or att.WEIGHTS_0 is None:
        raise InputError(f"{path}: mesh lacks POSITION, JOINTS_0 or WEIGHTS_0")
    verts = _accessor(gltf, blob, att.POSITION)
    nv = len(verts)
    if prim.indices is None:
        faces = np.arange(nv, dtype=np.int64).reshape(-1, 3)
    else:
        faces = _accessor(gltf, blob, prim.indices).astype(np.int64).reshape(-1, 3)
    if faces.min() < 0 or faces.max() >= nv:
        raise InputError(f"{path}: triangle index out of range")
    jidx = _accessor(gltf, blob, att.JOINTS_0).astype(np.int64)
    jw = _accessor(gltf, blob, att.WEIGHTS_0)
    skin = gltf.skins[0]
    skin_joints = tuple(int(j) for j in skin.joints)
    if jidx.shape != (nv, 4) or jw.shape != (nv, 4) or jidx.max() >= len(skin_joints):
        raise InputError(f"{path}: skin joints/weights do not match the mesh")
    tot = jw.sum(axis=1)
    if np.any(tot <= 0):
        raise InputError(f"{path}: a vertex has no skin weight")
    jw = jw / tot[:, None]
    if skin.inverseBindMatrices is None:
        ibm = np.tile(np.eye(4), (len(skin_joints), 1, 1))
    else:
        # glTF matrices are column-major.
        ibm = _accessor(gltf, blob, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)

    n = len(gltf.nodes)
    parents = np.full(n, -1, dtype=np.int64)
    for i, node in enumerate(gltf.nodes):
        for c in node.children or []:
            parents[c] = i
    if np.any((parents >= 0) & (parents >= np.arange(n))):
        # Simple evaluation needs parents before children, which CesiumMan satisfies.
        raise InputError(f"{path}: node order has a child before its parent; unsupported")
    trs = np.zeros((n, 10))
    trs[:, 6] = 1.0
    trs[:, 7:10] = 1.0
    fixed: dict[int, np.ndarray] = {}
    for i, node in enumerate(gltf.nodes):
        if node.matrix:
            fixed[i] = np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T
        if node.translation:
            trs[i, 0:3] = node.translation
        if node.rotation:
            trs[i, 3:7] = node.rotation
        if node.scale:
            trs[i, 7:10] = node.scale
    channels: list[_Channel] = []
    duration = 0.0
    if gltf.animations:
        anim = gltf.animations[0]
        for ch in anim.channels:
            smp = anim.samplers[ch.sampler]
            if ch.target.path not in ("translation", "rotation", "scale"):
                continue
            if smp.interpolation not in (None, "LINEAR", "STEP"):
                raise InputError(f"{path}: {smp.interpolation} animation is not supported")
            times = _accessor(gltf, blob, smp.input)[:, 0]
            vals = _accessor(gltf, blob, smp.output)
            if len(times) != len(vals) or np.any(np.diff(times) <= 0):
                raise InputError(f"{path}: animation sampler {ch.sampler} is malformed")
            channels.append(_Channel(int(ch.target.node), ch.target.path, times, vals,
                                     smp.interpolation == "STEP"))
            duration = max(duration, float(times[-1]))
    uv = _accessor(gltf, blob, att.TEXCOORD_0) if att.TEXCOORD_0 is not None else None
    texture = None
    try:
        mat = gltf.materials[prim.material]
        tex = gltf.textures[mat.pbrMetallicRoughness.baseColorTexture.index]
        img = gltf.images[tex.source]
        view = gltf.bufferViews[img.bufferView]
        data = blob[(view.byteOffset or 0):(view.byteOffset or 0) + view.byteLength]
        texture = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=np.uint8)
    except (TypeError, IndexError, AttributeError):
        texture = None      # untextured: a flat grey
    except OSError as e:
        raise InputError(f"{path}: cannot decode the base colour texture: {e}") from None
    names = tuple(node.name or f"node{i}" for i, node in enumerate(gltf.nodes))
    return GltfCharacter(verts, faces, uv, texture, jidx, jw, skin_joints, ibm, names, parents,
                         trs, fixed, channels, duration)

"""Limbs a frame did not see, followed from the frames that did (encoder side).

An arm lying against the body has no branch of its own in a frame's segmentation, and a frame
whose facing is misread can take the wrong branch for a limb. Both are mended from the
neighbouring frames. In a frame that saw the limb, the points nearest its bones are the limb's
model; in the frames after it the model is moved onto that frame's points by iterated closest
points (ICP), as two rigid parts: the upper limb (upper arm, thigh) turning about its root
joint (shoulder, hip), and the lower limb with its end (forearm and hand, shin and foot)
turning about the middle joint (elbow, knee). The root may move too, a little more dearly than
the parts turn: the frame's own shoulder or hip is only a starting point. Each step is one
Gauss–Newton step on the closest-point distances (point to point, pairs further apart than
TRIM dropped), with a small damping that keeps a step from jumping when few points pair up.

Coordinates: each frame's normalised coordinates (pccodec.skeleton.preprocess); all frames of
a sequence share their rotation and scale, so a model's offsets carry over between frames.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..motion.motion_estimation import axis_rotation
from ..motion.skeleton_model import COMPONENTS, PARENTS

LIMBS = ("LArm", "RArm", "LLeg", "RLeg")
BONE_RADIUS = 0.04    # model points: within this of a limb bone, nearer it than any other bone
MODEL_POINTS = 400    # about this many of them are kept
TRIM = 0.03           # closest-point pairs further apart than this are left out of a step
ON_SURFACE = 0.012    # a model point this near a frame's point counts as fitting
STEPS = 12
TURN_DAMPING = 1e-3   # per pair, per radian² (the distances are in body heights)
SHIFT_DAMPING = 3e-2  # per pair, per body height² of root movement
# A limb the frame found is taken for a wrong branch when the track from the frame before fits
# that frame this well and puts a joint of the limb this far from the found one. (Measured on
# the generated walks: tracks that follow the limb fit 0.9-1.0 in the frames that see it, a
# found fold or a mirrored arm lies 0.1-0.2 away.)
REJECT_FIT = 0.8
REJECT_DISTANCE = 0.08
# A fit this poor found no limb to follow (a capture that missed the arm): the limb keeps its
# pose from the frame before instead. (An arm lying on the body fits 0.5-0.7; the test body's
# arm left out of a frame, pulled onto the torso, 0.14.)
HOLD_FIT = 0.3


@dataclass(frozen=True)
class LimbModel:
    """A limb as a frame saw it: its joints (root, middle, end, tip) and the points of its two
    rigid parts."""

    joints: np.ndarray   # 4×3
    upper: np.ndarray    # points along root-middle
    lower: np.ndarray    # points along middle-end-tip


@dataclass(frozen=True)
class Pose:
    """Where a model lies in a frame: the root, and each part's rotation from the model."""

    root: np.ndarray
    upper: np.ndarray    # 3×3
    lower: np.ndarray    # 3×3

    @staticmethod
    def of(model: LimbModel) -> Pose:
        return Pose(model.joints[0].copy(), np.eye(3), np.eye(3))


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point of p (N×3) to the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def limb_model(q: np.ndarray, joints: np.ndarray, comp: str) -> LimbModel:
    """The model of limb `comp` from a frame's points `q` and its 20 joints."""
    root, mid, end, tip = COMPONENTS[comp]
    # Only points near the limb can belong to it; the other bones are asked about those only.
    near = np.min([segment_distance(q, joints[PARENTS[j]], joints[j]) for j in (mid, end, tip)],
                  axis=0) < BONE_RADIUS
    p = q[near]
    bones = [j for j in range(len(PARENTS)) if PARENTS[j] >= 0]
    d = np.stack([segment_distance(p, joints[PARENTS[j]], joints[j]) for j in bones], axis=1)
    nearest = np.asarray(bones)[np.argmin(d, axis=1)]
    upper, lower = p[nearest == mid], p[np.isin(nearest, [end, tip])]
    # A few hundred points pin two rigid parts down as well as thousands, at a fraction of
    # the cost: every k-th point is kept.
    step = max(1, (len(upper) + len(lower)) // MODEL_POINTS)
    return LimbModel(joints[[root, mid, end, tip]].copy(), upper[::step], lower[::step])


def _rotation(w: np.ndarray) -> np.ndarray:
    """Rotation by the vector w."""
    th = float(np.linalg.norm(w))
    return axis_rotation(w / th, th) if th > 1e-12 else np.eye(3)


def _cross_matrices(v: np.ndarray) -> np.ndarray:
    """M (n×3×3) with M[i] @ w = w × v[i]: how a point at v[i] moves when turned by w."""
    m = np.zeros((len(v), 3, 3))
    m[:, 0, 1], m[:, 0, 2] = v[:, 2], -v[:, 1]
    m[:, 1, 0], m[:, 1, 2] = -v[:, 2], v[:, 0]
    m[:, 2, 0], m[:, 2, 1] = v[:, 1], -v[:, 0]
    return m


def _place(model: LimbModel, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model's points (upper, lower) and joints (4×3) at `pose`."""
    j = model.joints
    mid = pose.root + pose.upper @ (j[1] - j[0])
    upper = pose.root + (model.upper - j[0]) @ pose.upper.T
    lower = mid + (model.lower - j[1]) @ pose.lower.T
    joints = np.stack([pose.root, mid, mid + pose.lower @ (j[2] - j[1]),
                       mid + pose.lower @ (j[3] - j[1])])
    return upper, lower, joints


def fit_limb(kd: cKDTree, model: LimbModel, start: Pose) -> tuple[Pose, np.ndarray, float]:
    """The model moved from `start` onto the points of `kd`: its pose, joints (4×3) and the
    fraction of its points that end on the surface."""
    pose = start
    for _ in range(STEPS):
        upper, lower, joints = _place(model, pose)
        x = np.vstack([upper, lower])
        dist, idx = kd.query(x)
        pair = dist < TRIM
        if pair.sum() < 6:
            break
        jac = np.zeros((len(x), 3, 9))
        jac[:, :, 0:3] = _cross_matrices(x - pose.root)
        jac[len(upper):, :, 3:6] = _cross_matrices(lower - joints[1])
        jac[:, :, 6:9] = np.eye(3)
        a = jac[pair].reshape(-1, 9)
        r = (kd.data[idx[pair]] - x[pair]).reshape(-1)
        n = float(pair.sum())
        damp = np.diag([TURN_DAMPING] * 6 + [SHIFT_DAMPING] * 3) * n
        step = np.linalg.solve(a.T @ a + damp, a.T @ r)
        turn = _rotation(step[0:3])
        # The lower part turns with the upper one, then about the middle joint.
        pose = Pose(pose.root + step[6:9], turn @ pose.upper,
                    _rotation(step[3:6]) @ turn @ pose.lower)
        if float(np.linalg.norm(step)) < 1e-4:
            break
    upper, lower, joints = _place(model, pose)
    pts = np.vstack([upper, lower])
    fit = float(np.mean(kd.query(pts)[0] < ON_SURFACE)) if len(pts) else 0.0
    return pose, joints, fit


def track_limbs(points: list[np.ndarray], joints: np.ndarray, found: list[set[str]]
                ) -> tuple[np.ndarray, list[set[str]], list[str]]:
    """Joints (F×20×3, each frame in its own normalised coordinates, as `points`) with every
    limb a frame did not see tracked from the nearest earlier frame that did (or, before the
    first such frame, from the first one, backwards); a found limb that its track from the
    frame before contradicts is tracked instead. Returns the joints, what each frame saw after
    the rejections, and one warning per run of tracked frames."""
    out = np.array(joints, dtype=np.float64, copy=True)
    seen = [set(f) for f in found]
    trees = [cKDTree(p) for p in points]
    tracked: dict[str, list[tuple[int, int]]] = {c: [] for c in LIMBS}   # (frame, source)
    for comp in LIMBS:
        idx = list(COMPONENTS[comp])
        model = pose = None
        source = -1
        for t in range(len(out)):
            if model is not None:
                fitted, j, fit = _follow(trees[t], model, pose, out[t, idx[0]])
                if comp in seen[t] and fit >= REJECT_FIT and float(np.max(np.linalg.norm(
                        j[1:] - out[t, idx[1:]], axis=1))) > REJECT_DISTANCE:
                    seen[t].discard(comp)
            if comp in seen[t]:
                model = limb_model(points[t], out[t], comp)
                pose, source = Pose.of(model), t
            elif model is not None:
                pose, out[t, idx] = fitted, j
                tracked[comp].append((t, source))
        first = next((t for t in range(len(out)) if comp in seen[t]), None)
        if first:
            model = limb_model(points[first], out[first], comp)
            pose = Pose.of(model)
            for t in range(first - 1, -1, -1):
                pose, out[t, idx], _ = _follow(trees[t], model, pose, out[t, idx[0]])
                tracked[comp].append((t, first))
    return out, seen, _warnings(tracked, found, seen)


def _follow(kd: cKDTree, model: LimbModel, previous: Pose, root: np.ndarray
            ) -> tuple[Pose, np.ndarray, float]:
    """The fit in one frame, started from the parts as in the frame before at this frame's
    root; that start itself when the fit is below HOLD_FIT."""
    start = Pose(root.copy(), previous.upper, previous.lower)
    pose, joints, fit = fit_limb(kd, model, start)
    if fit < HOLD_FIT:
        return start, _place(model, start)[2], fit
    return pose, joints, fit


def _warnings(tracked: dict[str, list[tuple[int, int]]], found: list[set[str]],
              seen: list[set[str]]) -> list[str]:
    out = []
    for comp, frames in tracked.items():
        for t, _ in sorted(frames):
            if comp in found[t] and comp not in seen[t]:
                out.append(f"frame {t}: {comp} found, but its track from the frame before "
                           "fits the points and disagrees: tracked instead")
        runs: list[list[int]] = []
        for t, src in sorted(frames):
            if runs and runs[-1][1] == t - 1 and runs[-1][2] == src:
                runs[-1][1] = t
            else:
                runs.append([t, t, src])
        for a, b, src in runs:
            span = f"frame {a}" if a == b else f"frames {a}-{b}"
            out.append(f"{span}: {comp} tracked from frame {src}, the nearest that shows it")
    return out

"""A procedural body of capsules around a known 20-joint skeleton, for tests and benchmarks.

Much simpler than the generated MakeHuman/CesiumMan sequences (pccodec.synth): limbs are
round, joints sit on capsule axes. It swings its arms and legs like a slow walk, and can lose
an arm, so the extractor can be checked quickly without any external data.
"""
from __future__ import annotations

import numpy as np

from ..motion.skeleton_model import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS
from .tracking import segment_distance

J = JOINT_INDEX
# (lateral, height, forward) of each joint, as fractions of the body height.
_REST = {
    "CShoulder": (0, .83, 0), "LShoulder": (.11, .81, 0), "LElbow": (.18, .65, 0),
    "LWrist": (.23, .51, .02), "LHand": (.245, .46, .025), "Head": (0, .925, .01),
    "Spine": (0, .68, 0), "Waist": (0, .54, 0), "LHip": (.06, .52, 0),
    "LKnee": (.065, .28, .01), "LAnkle": (.07, .045, -.01), "LFoot": (.07, .015, .09),
}
# Capsule radius per bone (named by its child joint), body heights.
_RADIUS = {"LShoulder": .03, "LElbow": .028, "LWrist": .022, "LHand": .018, "Head": .025,
           "Spine": .07, "Waist": .07, "LHip": .06, "LKnee": .05, "LAnkle": .035,
           "LFoot": .025}


def rest_joints(height: float = 1.75) -> np.ndarray:
    """20×3 joints, y up, facing +z (the body's left on +x), feet at y = 0."""
    out = np.zeros((NUM_JOINTS, 3))
    for name, (lat, hgt, fwd) in _REST.items():
        out[J[name]] = (lat, hgt, fwd)
        if name[0] == "L":
            out[J["R" + name[1:]]] = (-lat, hgt, fwd)
    return out * height


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def walk_pose(t: float, height: float = 1.75, amplitude: float = 0.35) -> np.ndarray:
    """Joints at phase t (radians): arms and legs swing about the shoulders and hips, opposite
    sides in antiphase, knees and elbows bend a little, the body drifts forward."""
    j = rest_joints(height)
    a = amplitude * np.sin(t)
    for side, sgn in (("L", 1.0), ("R", -1.0)):
        # Leg: swing about the hip, then bend the knee.
        hip = j[J[side + "Hip"]]
        r = _rot_x(-sgn * a)
        for n in ("Knee", "Ankle", "Foot"):
            j[J[side + n]] = hip + r @ (j[J[side + n]] - hip)
        knee = j[J[side + "Knee"]]
        rk = _rot_x(0.25 * (1 + np.sin(t + sgn * 1.2)))
        for n in ("Ankle", "Foot"):
            j[J[side + n]] = knee + rk @ (j[J[side + n]] - knee)
        # Arm: the opposite swing about the shoulder.
        sh = j[J[side + "Shoulder"]]
        ra = _rot_x(sgn * a)
        for n in ("Elbow", "Wrist", "Hand"):
            j[J[side + n]] = sh + ra @ (j[J[side + n]] - sh)
    j[:, 2] += 0.05 * height * t
    return j


def sample_body(joints: np.ndarray, spacing: float, rng: np.random.Generator,
                drop: tuple[str, ...] = ()) -> np.ndarray:
    """Surface points of the union of capsules, about `spacing` apart. `drop` names limbs
    ("LArm", ...) to leave out, as when a capture misses them."""
    height = float(joints[:, 1].max() - min(joints[:, 1].min(), 0.0)) / 0.925
    caps = []
    for j, p in enumerate(PARENTS):
        if p < 0:
            continue
        name = JOINT_NAMES[j]
        key = "L" + name[1:] if name[0] == "R" else name
        if drop and any(name in _limb(d) for d in drop):
            continue
        caps.append((joints[p], joints[j], _RADIUS.get(key, 0.03) * height))
    # The head: a sphere above the Head joint, joined to the neck.
    head_c = joints[J["Head"]]
    caps.append((head_c, head_c + np.array([0, 0.03 * height, 0]), 0.065 * height))
    # The torso: two thick capsules, shoulder to shoulder and hip to hip, filled by Spine.
    caps.append((joints[J["LShoulder"]], joints[J["RShoulder"]], 0.045 * height))
    caps.append((joints[J["LHip"]], joints[J["RHip"]], 0.065 * height))
    pts = []
    for a, b, r in caps:
        length = float(np.linalg.norm(b - a))
        area = 2 * np.pi * r * length + 4 * np.pi * r * r
        n = max(int(area / spacing ** 2), 20)
        pts.append(_capsule_points(a, b, r, n, rng))
    allp = np.concatenate(pts)
    # Keep only the outer surface of the union.
    keep = np.ones(len(allp), dtype=bool)
    for a, b, r in caps:
        keep &= segment_distance(allp, a, b) >= r * (1 - 1e-9)
    return allp[keep]


def _limb(comp: str) -> tuple[str, ...]:
    s = comp[0]
    if comp.endswith("Arm"):
        return (s + "Elbow", s + "Wrist", s + "Hand")
    return (s + "Knee", s + "Ankle", s + "Foot")


def _capsule_points(a: np.ndarray, b: np.ndarray, r: float, n: int,
                    rng: np.random.Generator) -> np.ndarray:
    # Random points around the axis, pushed out onto the surface along the direction from
    # their nearest axis point (not exactly uniform; enough for a test body).
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    p = a + rng.random((n, 1)) * (b - a) + r * v
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    c = a + t[:, None] * ab
    d = p - c
    nd = np.linalg.norm(d, axis=1, keepdims=True)
    return c + r * d / np.maximum(nd, 1e-12)

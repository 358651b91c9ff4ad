"""Figures of merit for extracted skeletons (tools/bench_skeleton.py and the tests)."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..motion.skeleton_model import COMPONENTS, bone_lengths
from .matching import swapped


def joint_error(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Per frame and joint distance (F×20), in the inputs' units."""
    return np.linalg.norm(est - gt, axis=-1)


def jitter(x: np.ndarray) -> float:
    """Mean norm of the second temporal difference over joints and inner frames."""
    if len(x) < 3:
        return 0.0
    return float(np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1).mean())


def lr_swaps(est: np.ndarray, gt: np.ndarray) -> int:
    """Frames × limb pairs (arms, legs) where the mirror assignment is closer to the truth."""
    n = 0
    for left, right in ((COMPONENTS["LArm"], COMPONENTS["RArm"]),
                        (COMPONENTS["LLeg"], COMPONENTS["RLeg"])):
        idx = list(left) + list(right)
        for t in range(len(est)):
            keep = np.linalg.norm(est[t, idx] - gt[t, idx], axis=-1).sum()
            mirror = np.linalg.norm(swapped(est[t], left, right)[idx] - gt[t, idx],
                                    axis=-1).sum()
            n += int(mirror < keep)
    return n


def bone_spread(x: np.ndarray) -> np.ndarray:
    """Per bone (max - min) / median length over the frames."""
    bl = bone_lengths(x)
    return (bl.max(axis=0) - bl.min(axis=0)) / np.maximum(np.median(bl, axis=0), 1e-12)


def distance_to_points(joints: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from each joint (20×3) to its nearest point of the cloud."""
    return cKDTree(points).query(joints)[0]


def inside_slice(joint: np.ndarray, points: np.ndarray, up: int = 1, half: float = 0.02,
                 reach: float = 0.25) -> bool:
    """Whether a joint lies within the body's cross-section at its height: points within
    `reach` of it (horizontally) in the slice |height - joint's| < `half` surround it on
    both sides along both horizontal axes. Units are the points' units."""
    sl = points[np.abs(points[:, up] - joint[up]) < half]
    hor = [a for a in range(3) if a != up]
    near = sl[np.linalg.norm(sl[:, hor] - joint[hor], axis=1) < reach]
    if len(near) == 0:
        return False
    return all(near[:, a].min() <= joint[a] <= near[:, a].max() for a in hor)

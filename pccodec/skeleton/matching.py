"""Left/right matching between consecutive frames (STC section 3.3; encoder side).

The paper aligns CShoulder of all frames, then swaps the arms (and the legs) of frame t+1 when
they sit closer to the opposite arm (leg) of frame t (its equation 1). Here the whole
assignment is compared, keep versus swap, both limbs of the pair at once, which is the same
test made symmetric.
"""
from __future__ import annotations

import numpy as np

from ..motion.skeleton_model import COMPONENTS, JOINT_INDEX

_ROOT = JOINT_INDEX["CShoulder"]
LIMB_PAIRS: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...] = (
    (COMPONENTS["LArm"], COMPONENTS["RArm"]),
    (COMPONENTS["LLeg"], COMPONENTS["RLeg"]),
)


def swapped(joints: np.ndarray, left: tuple[int, ...], right: tuple[int, ...]) -> np.ndarray:
    out = joints.copy()
    out[list(left)], out[list(right)] = joints[list(right)], joints[list(left)]
    return out


def match_to(prev: np.ndarray, cur: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """`cur` (20×3) with arms and legs swapped where that brings it closer to `prev`."""
    a = prev - prev[_ROOT]
    out = cur.copy()
    names = []
    for left, right in LIMB_PAIRS:
        b = out - out[_ROOT]
        keep = np.sum((a[list(left)] - b[list(left)]) ** 2) + \
            np.sum((a[list(right)] - b[list(right)]) ** 2)
        swap = np.sum((a[list(left)] - b[list(right)]) ** 2) + \
            np.sum((a[list(right)] - b[list(left)]) ** 2)
        if swap < keep:
            out = swapped(out, left, right)
            names.append("arms" if left == COMPONENTS["LArm"] else "legs")
    return out, names


def match_sequence(joints: np.ndarray) -> tuple[np.ndarray, list[tuple[int, str]]]:
    """Match every frame to the (already matched) frame before it; returns (F×20×3, swaps)."""
    out = np.array(joints, dtype=np.float64, copy=True)
    swaps: list[tuple[int, str]] = []
    for t in range(1, len(out)):
        out[t], names = match_to(out[t - 1], out[t])
        swaps += [(t, n) for n in names]
    return out, swaps


def order_warnings(joints: np.ndarray, margin: float = 0.7, floor: float = 0.01) -> list[str]:
    """Frames that look out of order: frame t+1 is much closer to t-1 than frame t is, and
    frame t is much closer to t+2 than t+1 is (two neighbours swapped)."""
    f = len(joints)
    if f < 4:
        return []

    def d(i: int, j: int) -> float:
        return float(np.mean(np.linalg.norm(joints[i] - joints[j], axis=-1)))

    out = []
    for t in range(1, f - 2):
        if d(t - 1, t) > floor and d(t + 1, t + 2) > floor and \
                d(t - 1, t + 1) < margin * d(t - 1, t) and d(t, t + 2) < margin * d(t + 1, t + 2):
            out.append(f"frames {t} and {t + 1} look swapped in time (each is closer to the "
                       "other's neighbour)")
    return out

"""Left/right matching between frames (STC section 3.3; encoder side).

The paper aligns CShoulder of all frames, then swaps the arms (and the legs) of frame t+1 when
they sit closer to the opposite arm (leg) of frame t (its equation 1). Here the whole
assignment is compared, keep versus swap, both limbs of the pair at once (the same test made
symmetric), and the choice is made for the whole sequence at once: the labelling of least total
cost, where each pair of consecutive frames costs the distance between their limbs as labelled,
and each frame whose labelling differs from its own (the initial skeleton's left/right, from the
body's facing) costs SWAP_PRIOR. Frame by frame, one bad frame (an arm found on the body, a
facing read backwards) decided the labelling of every frame after it; the whole-sequence choice
swaps a run of frames only when what it saves at the run's ends outweighs the run's length.
Two frames are compared on a pair only when both frames saw both of its limbs: the pose a limb
not seen holds (the template's) is no evidence, and one limb alone compares in one labelling
only.
"""
from __future__ import annotations

import numpy as np

from ..motion.skeleton_model import COMPONENTS, JOINT_INDEX

_ROOT = JOINT_INDEX["CShoulder"]
# (left component, right component, the name swaps are reported under)
LIMB_PAIRS: tuple[tuple[str, str, str], ...] = (("LArm", "RArm", "arms"), ("LLeg", "RLeg", "legs"))
# Cost of a frame labelled against its own left/right, in the units of the frame-to-frame cost
# (sum of squared joint distances of the pair's two limbs, body heights squared): consecutive
# frames of a walk cost 0.001-0.02, a mirrored pair 0.3-2 (measured on the generated walks).
SWAP_PRIOR = 0.02


def swapped(joints: np.ndarray, left: tuple[int, ...], right: tuple[int, ...]) -> np.ndarray:
    out = joints.copy()
    out[list(left)], out[list(right)] = joints[list(right)], joints[list(left)]
    return out


def _transition(a: np.ndarray, b: np.ndarray, found_a: set[str], found_b: set[str],
                left: str, right: str) -> np.ndarray:
    """2×2 cost of labelling frames a, b (CShoulder-aligned joints) as kept (0) or swapped (1):
    the squared distances between the limbs that end up with the same label; zero unless both
    frames saw both limbs."""
    cost = np.zeros((2, 2))
    if not {left, right} <= found_a or not {left, right} <= found_b:
        return cost
    for sa in (0, 1):
        for sb in (0, 1):
            for label in (0, 1):
                d = a[list(COMPONENTS[(left, right)[label ^ sa]])] - \
                    b[list(COMPONENTS[(left, right)[label ^ sb]])]
                cost[sa, sb] += float(np.sum(d * d))
    return cost


def _labels(joints: np.ndarray, found: list[set[str]], left: str, right: str,
            prior: float) -> np.ndarray:
    """Per frame 0 (keep) or 1 (swap) for one limb pair: the least-cost labelling (Viterbi)."""
    n = len(joints)
    rel = joints - joints[:, _ROOT:_ROOT + 1]
    unary = np.array([0.0, prior])
    total = unary.copy()
    back = np.zeros((n, 2), dtype=np.int64)
    for t in range(1, n):
        step = total[:, None] + _transition(rel[t - 1], rel[t], found[t - 1], found[t],
                                            left, right)
        back[t] = np.argmin(step, axis=0)
        total = step[back[t], [0, 1]] + unary
    out = np.zeros(n, dtype=np.int64)
    out[-1] = int(np.argmin(total))
    for t in range(n - 1, 0, -1):
        out[t - 1] = back[t, out[t]]
    return out


def match_sequence(joints: np.ndarray, found: list[set[str]] | None = None,
                   prior: float = SWAP_PRIOR) -> tuple[np.ndarray, list[tuple[int, str]]]:
    """Frames (F×20×3) with arms and legs swapped where the whole sequence's least-cost
    labelling says so. `found`: per frame, the limb components its initial skeleton saw (all,
    when None); only pairs seen whole are ever swapped, so `found` holds for the result too.
    Returns (joints, swaps as (frame, "arms" | "legs"))."""
    out = np.array(joints, dtype=np.float64, copy=True)
    seen = found if found is not None else \
        [{c for pair in LIMB_PAIRS for c in pair[:2]} for _ in range(len(out))]
    swaps: list[tuple[int, str]] = []
    if len(out) == 0:
        return out, swaps
    for left, right, name in LIMB_PAIRS:
        for t in np.flatnonzero(_labels(out, seen, left, right, prior)):
            out[t] = swapped(out[t], COMPONENTS[left], COMPONENTS[right])
            swaps.append((int(t), name))
    swaps.sort()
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

"""Left/right matching between frames and the out-of-order check."""
import itertools

import numpy as np

from pccodec.motion.skeleton_model import COMPONENTS
from pccodec.skeleton.capsule_body import walk_pose
from pccodec.skeleton.matching import (LIMB_PAIRS, SWAP_PRIOR, _labels, _transition,
                                       match_sequence, order_warnings, swapped)

LARM, RARM = COMPONENTS["LArm"], COMPONENTS["RArm"]
LLEG, RLEG = COMPONENTS["LLeg"], COMPONENTS["RLeg"]


def walk(n=10):
    return np.stack([walk_pose(0.3 * k, height=1.0) for k in range(n)])


def test_swapped_limbs_are_swapped_back():
    gt = walk()
    bad = gt.copy()
    bad[3] = swapped(bad[3], LARM, RARM)
    bad[6] = swapped(swapped(bad[6], LLEG, RLEG), LARM, RARM)
    out, swaps = match_sequence(bad)
    assert np.allclose(out, gt)
    assert (3, "arms") in swaps and (6, "legs") in swaps and (6, "arms") in swaps
    # A swap that persists from frame 7 on (a facing read backwards) is undone in every later
    # frame; a run of most of the frames is taken as the convention instead.
    bad = gt.copy()
    bad[7:] = np.stack([swapped(f, LARM, RARM) for f in bad[7:]])
    out, _ = match_sequence(bad)
    assert np.allclose(out, gt)
    bad = gt.copy()
    bad[4:] = np.stack([swapped(f, LARM, RARM) for f in bad[4:]])
    out, swaps = match_sequence(bad)
    assert np.allclose(out[4:], bad[4:]) and swaps == [(t, "arms") for t in range(4)]


def test_labelling_is_the_least_cost_one():
    # Against every one of the 2^n labellings of a noisy sequence with limbs missing at random.
    rng = np.random.default_rng(3)
    n = 7
    joints = walk(n) + rng.normal(0, 0.05, (n, 20, 3))
    found = [{c for c in ("LArm", "RArm", "LLeg", "RLeg") if rng.random() < 0.7} for _ in range(n)]
    rel = joints - joints[:, 0:1]
    for left, right, _ in LIMB_PAIRS:
        best = min(itertools.product((0, 1), repeat=n), key=lambda lab: (
            SWAP_PRIOR * sum(lab) + sum(_transition(rel[t - 1], rel[t], found[t - 1], found[t],
                                                    left, right)[lab[t - 1], lab[t]]
                                        for t in range(1, n))))
        assert tuple(_labels(joints, found, left, right, SWAP_PRIOR)) == best


def test_a_limb_not_seen_is_no_evidence():
    # Frame 3 is mirrored but saw only one arm: its arms keep their own labels (the carried-over
    # pose of the other is no evidence), while its mirrored legs, both seen, are swapped back.
    gt = walk()
    bad = gt.copy()
    bad[3] = swapped(swapped(bad[3], LARM, RARM), LLEG, RLEG)
    found = [{"LArm", "RArm", "LLeg", "RLeg"} for _ in gt]
    found[3] = {"LArm", "LLeg", "RLeg"}
    out, swaps = match_sequence(bad, found)
    assert swaps == [(3, "legs")]
    assert np.allclose(out[3], swapped(gt[3], LARM, RARM))


def test_consistent_sequence_is_untouched():
    gt = walk()
    out, swaps = match_sequence(gt)
    assert swaps == [] and np.array_equal(out, gt)


def test_order_warning_for_swapped_frames_only():
    gt = walk(12)
    assert order_warnings(gt) == []
    bad = gt.copy()
    bad[[5, 6]] = bad[[6, 5]]
    w = order_warnings(bad)
    assert len(w) == 1 and "frames 5 and 6" in w[0]

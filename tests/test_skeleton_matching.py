"""Left/right matching between frames and the out-of-order check."""
import numpy as np

from pccodec.motion.skeleton_model import COMPONENTS
from pccodec.skeleton.capsule_body import walk_pose
from pccodec.skeleton.matching import match_sequence, order_warnings, swapped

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
    # A swap that persists from frame 4 on is undone in every later frame.
    bad = gt.copy()
    bad[4:] = np.stack([swapped(f, LARM, RARM) for f in bad[4:]])
    out, _ = match_sequence(bad)
    assert np.allclose(out, gt)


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

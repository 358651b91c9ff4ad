"""Pieces of the initial skeleton (pccodec/skeleton/initial.py) on hand-made inputs."""
import numpy as np
from scipy.spatial import cKDTree

from pccodec.skeleton.initial import _neck_base, _toward_surface, merge_split

TD = 0.01 + 0.02 * np.arange(25)     # ring depths below the top of the head


def test_neck_base_is_where_the_trunk_widens_below_the_neck():
    # Head widest at 0.11, neck narrowest at 0.15, shoulders from 0.19.
    width = np.array([.01, .03, .045, .06, .07, .075, .07, .055, .06, .09, .1, .1, .1,
                      .09, .08, .08, .08, .08, .08, .08, .08, .08, .08, .08, .08])
    d = _neck_base(TD, width)
    assert d is not None and TD[8] < d < TD[9]      # 1.3 × 0.055 is reached between them


def test_narrow_chest_below_the_shoulders_is_not_the_neck():
    # A hunched body: the neck hardly narrows (0.068 after a 0.075 head) and the chest below
    # the arms (0.05 from depth 0.29) is narrower than it. The neck base is still the first
    # widening below the head, not 1.3 × the chest further down.
    width = np.array([.01, .03, .045, .06, .07, .075, .07, .068, .095, .1, .1, .1, .1,
                      .09, .05, .05, .055, .06, .07, .08, .09, .09, .09, .09, .09])
    d = _neck_base(TD, width)
    assert d is not None and TD[7] < d < TD[8], d


def test_no_widening_means_no_neck():
    width = np.linspace(0.01, 0.07, 8).tolist() + [0.07] * 17
    assert _neck_base(TD, np.array(width)) is None


def _cylinder(radius: float, n: int = 4000, seed: int = 0) -> np.ndarray:
    # A vertical tube around the y axis, height 0.4: a stand-in for a thick trunk.
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 2 * np.pi, n)
    return np.stack([radius * np.cos(a), rng.uniform(0, 0.4, n), radius * np.sin(a)], axis=1)


def test_deep_joint_moves_to_max_depth_inside():
    q = _cylinder(0.08)
    kd = cKDTree(q)
    centre = np.array([0.0, 0.2, 0.0])
    moved = _toward_surface(q, kd, centre, 0.026)
    assert abs(kd.query(moved)[0] - 0.026) < 0.003
    assert np.hypot(moved[0], moved[2]) < 0.08 and abs(moved[1] - 0.2) < 0.01
    # Along a given direction: toward the back (-z) only.
    back = _toward_surface(q, kd, centre, 0.026, back=np.array([0.0, 0.0, -1.0]))
    assert abs(back[0]) < 1e-9 and -0.08 < back[2] < -0.05
    # Square to a bone along x: no movement along x.
    sq = _toward_surface(q, kd, centre + [0.01, 0, 0], 0.026, across=np.array([1.0, 0, 0]))
    assert abs(sq[0] - 0.01) < 1e-9 and kd.query(sq)[0] <= 0.0261


def test_shallow_joint_stays():
    q = _cylinder(0.03)
    j = np.array([0.0, 0.2, 0.01])
    assert np.array_equal(_toward_surface(q, cKDTree(q), j, 0.026), j)


def test_merge_split_reaches_the_count_and_keeps_the_attachment():
    # Uneven chain along x: merging takes the short edges first, the attachment stays put.
    x = np.array([0.0, 0.01, 0.02, 0.1, 0.2, 0.21, 0.4])
    chain = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    out = merge_split(chain, 4)
    assert out.shape == (4, 3)
    assert np.array_equal(out[-1], chain[-1])
    assert np.all(np.diff(out[:, 0]) > 0)          # order along the limb is kept
    # Too few nodes: the longest edge is split until the count matches.
    two = np.array([[0.0, 0, 0], [0.3, 0, 0]])
    assert np.allclose(merge_split(two, 4)[:, 0], [0.0, 0.075, 0.15, 0.3])

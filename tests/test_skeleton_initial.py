"""Pieces of the initial skeleton (pccodec/skeleton/initial.py) on hand-made inputs."""
import numpy as np
from scipy.spatial import cKDTree

from pccodec.skeleton.initial import (Params, _cut_tip, _elbow_leaf, _head_loop, _limb_chain,
                                      _neck_base, _torso_check, _toward_surface, _Tree)
from pccodec.skeleton.segmentation import PatchGraph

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


def test_cut_tip_is_a_wrist_only_when_the_ring_is_big_and_the_arm_short():
    p = Params()
    cut = np.array([26, 31, 38, 34, 41, 34, 46])        # the arm ends where the hand touches
    assert _cut_tip(cut, 0.22, p)
    assert not _cut_tip(np.array([2, 17, 47, 56, 42, 34]), 0.22, p)   # a fingertip
    assert not _cut_tip(cut, 0.33, p)                    # a whole arm's length: a fist


def _arm_on_chest(with_elbow: bool) -> tuple[_Tree, list[int]]:
    # Head top 0, neck 1, chest 2, trunk 3-4; a hand 5-9 lying on the chest (joined to it at
    # 9); 10 branches off inside the hand (a finger), 11-12 an elbow branch off the forearm,
    # 13 the chin (shallow).
    c = [(0, 1.0, 0), (0, .9, 0), (0, .8, .05), (0, .7, .05), (0, .6, 0),
         (0, .8, .25), (0, .8, .2), (-.02, .79, .15), (-.04, .78, .12), (-.06, .76, .1),
         (-.11, .71, .08), (-.09, .74, .09), (-.12, .7, .07), (-.05, .9, .1)]
    e = [(0, 1), (1, 2), (2, 3), (3, 4), (2, 9), (8, 9), (7, 8), (6, 7), (5, 6), (6, 10),
         (9, 11), (11, 12), (1, 13)]
    dist = [0, .1, .2, .3, .4, .5, .48, .43, .4, .37, .5, .42, .45, .15]
    if not with_elbow:
        c, dist, e = c[:11] + c[13:], dist[:11] + dist[13:], [(1, 11) if x == (1, 13) else x
                                                              for x in e if 11 not in x]
    n = len(c)
    pg = PatchGraph(np.zeros(1, dtype=np.int64), np.array(c, dtype=np.float64),
                    np.ones(n, dtype=np.int64), np.arange(n), np.array(dist, dtype=np.float64),
                    np.array(e, dtype=np.int64), 0)
    return _Tree(pg), [5, 6, 7, 8, 9]


def test_elbow_leaf_is_the_branch_off_the_forearm():
    tree, arm = _arm_on_chest(True)
    shoulder, wrist = np.array([-0.1, 0.8, 0.0]), tree.pg.centroid[7]
    got = _elbow_leaf(tree, arm, 2, shoulder, wrist, 0.3, Params())
    # Not the finger (it fits the distances better but joins the hand below the wrist), not
    # the chin (above the shoulders): the elbow branch's tip.
    assert got is not None and np.allclose(got, tree.pg.centroid[12])
    tree, arm = _arm_on_chest(False)
    assert _elbow_leaf(tree, arm, 2, shoulder, wrist, 0.3, Params()) is None


def test_shin_length_follows_the_leg_length():
    # A body with shorter legs for its height (CesiumMan's) has shorter shins: the knee moves
    # down the leg with the leg length given, ankles and feet stay.
    from pccodec.skeleton import preprocess as pre
    from pccodec.skeleton.capsule_body import sample_body, walk_pose
    from pccodec.skeleton.initial import J, initial_skeleton

    pts = sample_body(walk_pose(0.0), 0.012, np.random.default_rng(0))
    fn = pre.make_normalisation(pts, np.array([0.0, 1.0, 0.0]))
    q = pre.voxel_downsample(fn.forward(pts), 0.01)
    own = initial_skeleton(q)
    assert own.leg_length is not None and 0.4 < own.leg_length < 0.6
    short = initial_skeleton(q, leg_length=0.8 * own.leg_length)
    # leg_geodesic = 0 turns the scaling off: the given length changes nothing.
    off = Params(leg_geodesic=0)
    assert np.array_equal(initial_skeleton(q, off, leg_length=0.8 * own.leg_length).joints,
                          initial_skeleton(q, off).joints)
    for s in "LR":
        shin = [np.linalg.norm(x.joints[J[s + "Knee"]] - x.joints[J[s + "Ankle"]])
                for x in (own, short)]
        assert 0.03 < shin[0] - shin[1] < 0.07, shin
        for name in ("Ankle", "Foot"):
            assert np.abs(own.joints[J[s + name]] - short.joints[J[s + name]]).max() < 2e-3


def _torso(width, depth, n=4000, seed=0):
    """Points of an upright elliptic tube (a trunk from the neck, depth 0.15, to the crotch,
    0.45) cut into ten rings, as the trunk's patches."""
    rng = np.random.default_rng(seed)
    a, h = rng.uniform(0, 2 * np.pi, n), rng.uniform(0.45, 0.85, n)
    q = np.stack([0.5 * width * np.cos(a), h, 0.5 * depth * np.sin(a)], axis=1)
    labels = np.minimum(((0.85 - h) / 0.04).astype(int), 9)
    dist = 0.15 + 0.03 * np.arange(10) + 0.015
    pg = PatchGraph(labels, np.zeros((10, 3)), np.bincount(labels, minlength=10),
                    np.arange(10), dist, np.zeros((0, 2), dtype=int), 0)
    return q, pg


def _turned(deg):
    r = np.radians(deg)
    return np.array([np.sin(r), 0.0, np.cos(r)])


def test_torso_overrules_feet_that_turn_far_from_it():
    q, pg = _torso(0.34, 0.2)        # wide along x: the body faces +z or -z
    p = Params()
    trunk = list(range(10))
    # Feet 50 degrees off: the torso's facing, on the feet's side (+z, or -z when they point
    # backwards).
    assert np.allclose(_torso_check(q, pg, trunk, 0.15, 0.45, _turned(50), p), [0, 0, 1],
                       atol=0.05)
    assert np.allclose(_torso_check(q, pg, trunk, 0.15, 0.45, _turned(180 + 50), p),
                       [0, 0, -1], atol=0.05)
    # 20 degrees off: the feet are more precise, and kept.
    assert np.array_equal(_torso_check(q, pg, trunk, 0.15, 0.45, _turned(20), p), _turned(20))
    # A torso about as deep as wide (CesiumMan's box) has no axis to go by.
    q, pg = _torso(0.26, 0.22)
    assert np.array_equal(_torso_check(q, pg, trunk, 0.15, 0.45, _turned(50), p), _turned(50))


def _arm_loop(hand_from: int):
    """Patches of a trunk (0, the top of the head, down to 7) and a right arm in two halves:
    the shoulder half (8, 9) leaves the trunk at patch 4, below the neck; the hand half
    (11 the hand, 12, 13, 10) hangs from trunk patch `hand_from` (1: the hand touches the
    head). The tree cuts the loop between 9 and 10, which are leaves beside each other."""
    trunk = [(0, 1.0 - 0.05 * k, 0) for k in range(8)]
    shoulder_half = [(-0.1, 0.75, 0), (-0.18, 0.72, 0), (-0.24, 0.8, 0)]        # 8, 9, 10
    hand_half = [(-0.08, 0.93, 0.02), (-0.13, 0.9, 0.03), (-0.2, 0.85, 0.04)]   # 11, 12, 13
    if hand_from != 1:
        hand_half = [(x, y - 0.3, z) for x, y, z in hand_half]
    centroid = np.array(trunk + shoulder_half + hand_half, dtype=float)
    edges = [(k, k + 1) for k in range(7)] + [(4, 8), (8, 9), (9, 10), (hand_from, 11),
                                              (11, 12), (12, 13), (10, 13)]
    n = len(centroid)
    pg = PatchGraph(np.arange(n), centroid, np.full(n, 50), np.arange(n), np.zeros(n),
                    np.array(edges), 0)
    pg.dist[:] = _Tree(pg).d         # as the level sets would have it
    return _Tree(pg), set(range(8))


def test_a_hand_on_the_head_is_read_round_the_loop():
    # From either leaf, the arm runs from the hand (where it meets the head) to the shoulder,
    # and the hand's half is returned (to be kept out of the shoulder band).
    tree, trunk = _arm_loop(hand_from=1)
    assert [n for n in tree.leaves() if n >= 8] == [9, 10]
    p = Params()
    for leaf in (9, 10):
        loop = _head_loop(tree, leaf, trunk, _limb_chain(tree, leaf, trunk), 0.19, p)
        assert loop is not None
        poly, hand_half = loop
        np.testing.assert_allclose(poly, tree.pg.centroid[[11, 12, 13, 10, 9, 8]])
        assert sorted(hand_half) == [10, 11, 12, 13]
    # A hand on the hip closes a loop too, but below the neck: not read this way.
    tree, trunk = _arm_loop(hand_from=7)
    cut = [int(n) for n in tree.leaves() if n >= 8]
    assert cut == [10, 13]
    for leaf in cut:
        assert _head_loop(tree, leaf, trunk, _limb_chain(tree, leaf, trunk), 0.19, p) is None

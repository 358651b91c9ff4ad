"""Encoder-side motion estimation with the decoder's prediction, on a synthetic capsule body."""
import numpy as np
import pytest

from _motion_body import DEPTH, body_voxels, rotate_about, t_pose_joints
from pccodec.motion import motion_estimation as me
from pccodec.motion.predict import reference_skin, predict_frame
from pccodec.motion.skinning_common import identity_transforms


@pytest.fixture(scope="module")
def key():
    joints = t_pose_joints()
    return body_voxels(joints), joints


def _residual(pred, target):
    return me.residual_count(pred, me.target_codes(target, DEPTH))


def test_residual_count_is_xor_size():
    a = np.array([[0, 0, 0], [1, 2, 3], [5, 5, 5]])
    b = np.array([[1, 2, 3], [7, 7, 7]])
    assert me.residual_count(a, me.target_codes(b, 4)) == 3
    assert me.residual_count(a, me.target_codes(a, 4)) == 0


def test_axis_angle_takes_a_to_b():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b = rng.normal(size=3), rng.normal(size=3)
        r = me._axis_angle_matrix(a, b)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.allclose(r @ a / np.linalg.norm(a), b / np.linalg.norm(b), atol=1e-9)
    r = me._axis_angle_matrix(np.array([1.0, 0, 0]), np.array([-2.0, 0, 0]))
    assert np.allclose(r @ [1, 0, 0], [-1, 0, 0]) and np.isclose(np.linalg.det(r), 1)


def test_quantised_transforms_round_trip():
    rng = np.random.default_rng(1)
    joints_q = rng.integers(100, 400, size=(20, 3))
    rots = np.stack([me._axis_angle_matrix(rng.normal(size=3), rng.normal(size=3))
                     for _ in range(20)])
    shifts = rng.normal(scale=30, size=(20, 3))
    q = me.quantise_transforms(rots, shifts, joints_q)
    r2, s2 = me._dequantise(q, joints_q)
    assert np.abs(r2 - rots).max() < 3e-4
    assert np.abs(s2 - shifts).max() < 0.3


def test_rigid_motion_of_whole_body_leaves_tiny_residual(key):
    vox, joints = key
    kq = me.quantise_skeleton(joints, DEPTH)
    centre = kq[0].astype(np.float64)
    move = np.array([6.3, -4.2, 5.6])
    rot_body = lambda p: rotate_about(rotate_about(p, centre, [0, 1, 0], 25), centre,
                                      [1, 0, 0], 8) + move
    target = np.unique(np.floor(rot_body(vox.astype(np.float64)) + 0.5).astype(np.int64),
                       axis=0)
    t = me.estimate_motion(vox, kq, target, rot_body(kq.astype(np.float64)), DEPTH,
                           refine=False)
    pred, _ = predict_frame(vox, None, kq, t, DEPTH)
    still = _residual(predict_frame(vox, None, kq, None, DEPTH)[0], target)
    moved = _residual(pred, target)
    # What is left comes from rounding: translations travel in 1/16 voxel, so a few per cent
    # of the voxels sit within that much of a rounding boundary and land one cell over.
    assert moved < 0.08 * len(target)
    assert still > 1.5 * len(target)


def _bend(joints):
    # About one frame's worth of a fast movement: the whole left forearm and right shin swing.
    j = joints.copy()
    j[[3, 4]] = rotate_about(j[[3, 4]], j[2], [0, 1, 0], 10)       # left elbow
    j[[18, 19]] = rotate_about(j[[18, 19]], j[17], [1, 0, 0], 8)   # right knee
    return j


def test_bent_limbs_predicted_better_with_deformation(key):
    vox, joints = key
    tj = _bend(joints)
    target = body_voxels(tj)
    skin = reference_skin(vox, me.quantise_skeleton(joints, DEPTH), DEPTH)
    stats = {}
    t = me.estimate_motion(vox, joints, target, tj, DEPTH, refine=True, skin=skin, stats=stats)
    kq = me.quantise_skeleton(joints, DEPTH)
    none = _residual(predict_frame(vox, None, kq, None, DEPTH)[0], target)
    refined = _residual(predict_frame(vox, None, kq, t, DEPTH, skin)[0], target)
    assert refined == stats["refined"] <= stats["initial"]
    assert stats["initial"] < none / 2.5
    # Identity transforms are exactly "no deformation".
    assert _residual(predict_frame(vox, None, kq, identity_transforms(), DEPTH)[0],
                     target) == none


def test_refinement_repairs_a_wrong_skeleton(key):
    vox, joints = key
    tj = _bend(joints)
    target = body_voxels(tj)
    wrong = tj.copy()
    wrong[[13, 14, 15]] += np.array([4.0, 0.0, 3.0])      # a knee misplaced by 5 voxels
    wrong[[3, 4]] = rotate_about(wrong[[3, 4]], wrong[2], [0, 0, 1], 12)
    stats = {}
    me.estimate_motion(vox, joints, target, wrong, DEPTH, refine=True, stats=stats)
    assert stats["refined"] < 0.8 * stats["initial"]


def test_bad_skeletons_raise_input_error(key):
    from pccodec.errors import InputError
    vox, joints = key
    with pytest.raises(InputError):
        me.estimate_motion(vox, joints[:10], vox, joints, DEPTH)
    bad = joints.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError):
        me.estimate_motion(vox, joints, vox, bad, DEPTH)

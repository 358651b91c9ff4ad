"""Skinning weights, fixed-point LBS and voxelisation: numba kernels against the plain-Python
reference (bit-exact, random inputs), and the properties the prediction relies on."""
import numpy as np
import pytest
from _motion_body import random_transforms

from pccodec.errors import InputError
from pccodec.motion import reference as ref
from pccodec.motion import skinning_common as sc
from pccodec.motion.predict import reference_skin, predict_frame
from pccodec.morton import morton_codes
from pccodec.motion.voxelise import voxelise


def _random_transforms(rng, spread=1.0, trans=2000):
    return random_transforms(rng, spread, trans)


@pytest.mark.parametrize("seed,depth,k", [(0, 10, 4), (1, 8, 2), (2, 14, 3), (3, 21, 4),
                                          (4, 5, 1), (5, 12, 4)])
def test_weights_match_reference(seed, depth, k):
    rng = np.random.default_rng(seed)
    vox = rng.integers(0, 1 << depth, size=(600, 3))
    joints = rng.integers(0, 1 << depth, size=(20, 3))
    joints[7] = joints[6]                       # a degenerate bone (zero length)
    vox[:20] = joints                           # voxels exactly on joints: tie-breaking
    bones, weights = sc.skinning_weights(vox, joints, depth, k)
    rb, rw = ref.ref_skinning_weights(vox.tolist(), joints.tolist(), depth, k)
    assert np.array_equal(bones, np.array(rb))
    assert np.array_equal(weights, np.array(rw))
    assert np.all(weights.sum(axis=1) == sc.WEIGHT_ONE)
    assert np.all(weights >= 0)
    assert np.all(weights[:, 0] == weights.max(axis=1))     # the nearest bone weighs most


@pytest.mark.parametrize("seed", range(5))
def test_rotation_matrix_matches_reference(seed):
    rng = np.random.default_rng(seed)
    for _ in range(200):
        q = rng.integers(-sc.QUAT_ONE, sc.QUAT_ONE + 1, size=4)
        q[0] = abs(q[0])
        if int(np.dot(q, q)) < sc.QUAT_NORM_MIN:
            continue
        m = sc.rotation_matrix_q(*(np.int64(v) for v in q))
        assert m.tolist() == ref.ref_rotation_matrix(*(int(v) for v in q))
        # Close to orthogonal: the only error is one rounding per entry.
        mf = m / sc.QUAT_ONE
        assert np.abs(mf @ mf.T - np.eye(3)).max() < 1e-3


@pytest.mark.parametrize("seed,depth", [(0, 10), (1, 21), (2, 16), (3, 6)])
def test_skin_matches_reference(seed, depth):
    rng = np.random.default_rng(seed)
    vox = rng.integers(0, 1 << depth, size=(500, 3))
    joints = rng.integers(0, 1 << depth, size=(20, 3))
    bones, weights = sc.skinning_weights(vox, joints, depth, 4)
    for spread, trans in ((0.05, 40), (2.0, sc.TRANS_MAX)):
        t = _random_transforms(rng, spread, trans)
        out = sc.skin_voxels(vox, bones, weights, t, joints)
        expect = ref.ref_skin_voxels(vox.tolist(), bones.tolist(), weights.tolist(),
                                     t.tolist(), joints.tolist())
        assert np.array_equal(out, np.array(expect))


def test_skin_extreme_values_match_reference():
    depth = sc.MOTION_MAX_DEPTH
    top = (1 << depth) - 1
    vox = np.array([[0, 0, 0], [top, top, top], [top, 0, top], [0, top, 0]])
    joints = np.zeros((20, 3), dtype=np.int64)
    joints[::2] = top
    bones, weights = sc.skinning_weights(vox, joints, depth, 4)
    t = sc.identity_transforms()
    t[:, 0] = 0
    t[:, 1] = sc.QUAT_ONE                      # 180 degrees about x
    t[::3, 4:] = sc.TRANS_MAX
    t[1::3, 4:] = -sc.TRANS_MAX
    out = sc.skin_voxels(vox, bones, weights, t, joints)
    expect = ref.ref_skin_voxels(vox.tolist(), bones.tolist(), weights.tolist(), t.tolist(),
                                 joints.tolist())
    assert np.array_equal(out, np.array(expect))


@pytest.mark.parametrize("seed,depth,colours", [(0, 5, True), (1, 3, True), (2, 10, False),
                                                (3, 21, True)])
def test_voxelise_matches_reference(seed, depth, colours):
    rng = np.random.default_rng(seed)
    hi = 1 << depth
    pts = rng.integers(-3, hi + 3, size=(3000, 3))
    pts[1000:2000] = pts[:1000]                 # many duplicates
    cols = rng.integers(0, 256, size=(3000, 3)).astype(np.uint8) if colours else None
    v, c = voxelise(pts, cols, depth)
    rv, rc_ = ref.ref_voxelise(pts.tolist(), None if cols is None else cols.tolist(), depth)
    assert np.array_equal(v.reshape(-1, 3), np.array(rv).reshape(-1, 3))
    if colours:
        assert np.array_equal(c, np.array(rc_, dtype=np.uint8).reshape(-1, 3))
    else:
        assert c is None


def test_morton_order_is_x_major():
    vox = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0], [2, 0, 0]])
    assert morton_codes(vox).tolist() == [4, 2, 1, 0, 32]
    assert [ref.ref_morton(tuple(v), 3) for v in vox.tolist()] == [4, 2, 1, 0, 32]


def test_identity_prediction_is_the_key_frame():
    rng = np.random.default_rng(7)
    depth = 10
    vox = np.unique(rng.integers(100, 900, size=(20000, 3)), axis=0)
    rng.shuffle(vox)
    cols = rng.integers(0, 256, size=vox.shape).astype(np.uint8)
    joints = rng.integers(100, 900, size=(20, 3))
    pv, pc = predict_frame(vox, cols, joints, sc.identity_transforms(), depth)
    order = np.argsort(morton_codes(vox), kind="stable")
    assert np.array_equal(pv, vox[order])
    assert np.array_equal(pc, cols[order])
    nv, nc = predict_frame(vox, cols, joints, None, depth)        # --motion none
    assert np.array_equal(nv, pv) and np.array_equal(nc, pc)


def test_cached_skin_gives_same_prediction():
    rng = np.random.default_rng(8)
    vox = rng.integers(0, 1024, size=(5000, 3))
    joints = rng.integers(0, 1024, size=(20, 3))
    t = _random_transforms(rng, 0.05, 100)
    skin = reference_skin(vox, joints, 10)
    a = predict_frame(vox, None, joints, t, 10, skin)
    b = predict_frame(vox, None, joints, t, 10)
    assert np.array_equal(a[0], b[0]) and a[1] is None
    with pytest.raises(InputError):
        predict_frame(vox[:10], None, joints, t, 10, skin)


def test_bad_inputs_raise_input_error():
    rng = np.random.default_rng(9)
    vox = rng.integers(0, 1024, size=(100, 3))
    joints = rng.integers(0, 1024, size=(20, 3))
    t = sc.identity_transforms()
    with pytest.raises(InputError):
        predict_frame(vox, None, joints, t, 9)                 # voxels off a 2^9 grid
    with pytest.raises(InputError):
        predict_frame(vox, None, joints[:19], t, 10)
    with pytest.raises(InputError):
        predict_frame(vox.astype(float), None, joints, t, 10)
    with pytest.raises(InputError):
        predict_frame(vox, None, joints, t, 0)
    bad = t.copy()
    bad[3, 0] = -5
    with pytest.raises(InputError):
        predict_frame(vox, None, joints, bad, 10)
    bad = t.copy()
    bad[3, 5] = sc.TRANS_MAX + 1
    with pytest.raises(InputError):
        predict_frame(vox, None, joints, bad, 10)
    with pytest.raises(InputError):
        sc.skinning_weights(vox, joints, 10, k=5)


def test_decoder_side_imports_no_encoder_libraries():
    import subprocess
    import sys
    # numba itself pulls in a few scipy modules when scipy is installed: compare against it.
    code = ("import sys, numba; base = set(sys.modules); "
            "import pccodec.motion.predict, pccodec.motion.motion_syntax; "
            "new = [m for m in set(sys.modules) - base if m.split('.')[0] in "
            "('scipy', 'open3d', 'trimesh') or m == 'pccodec.motion.motion_estimation']; "
            "print(','.join(sorted(new)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_empty_key_frame_predicts_empty():
    joints = np.zeros((20, 3), dtype=np.int64)
    v, c = predict_frame(np.zeros((0, 3), np.int64), np.zeros((0, 3), np.uint8), joints,
                         sc.identity_transforms(), 10)
    assert v.shape == (0, 3) and c.shape == (0, 3)


def test_pruned_weights_on_a_coherent_body_match_reference():
    # Morton-ordered surface voxels make the per-block bone pruning bite; each voxel's result
    # must still be the specification's.
    from _motion_body import DEPTH, body_voxels, t_pose_joints
    joints = t_pose_joints()
    vox, _ = voxelise(body_voxels(joints), None, DEPTH)
    jq = np.floor(joints + 0.5).astype(np.int64)
    bones, weights = sc.skinning_weights(vox, jq, DEPTH, 4)
    pick = np.random.default_rng(3).choice(len(vox), 1500, replace=False)
    rb, rw = ref.ref_skinning_weights(vox[pick].tolist(), jq.tolist(), DEPTH, 4)
    assert np.array_equal(bones[pick], np.array(rb))
    assert np.array_equal(weights[pick], np.array(rw))

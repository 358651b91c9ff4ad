"""The encoder's bone-search kernels against the plain-Python reference, and against the
decoder's own skinning."""
import numpy as np
import pytest

from pccodec.motion import reference as ref
from pccodec.motion import skinning_common as sc
from pccodec.motion.motion_search import bone_score, cell_table, split_blend
from pccodec.morton import morton_codes


def _setup(seed, depth=8, n=800):
    rng = np.random.default_rng(seed)
    vox = rng.integers(0, 1 << depth, size=(n, 3))
    joints = rng.integers(0, 1 << depth, size=(20, 3))
    bones, weights = sc.skinning_weights(vox, joints, depth, 4)
    t = sc.identity_transforms()
    q = np.array([1.0, 0, 0, 0]) + 0.1 * rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t[:, :4] = np.round(q * sc.QUAT_ONE)
    t[:, 4:] = rng.integers(-64, 65, size=(20, 3))
    rot, off = sc.bone_affines(t, joints)
    return rng, vox, joints, bones, weights, t, rot, off


@pytest.mark.parametrize("seed", range(4))
def test_split_blend_and_score_match_reference(seed):
    depth = 8
    rng, vox, joints, bones, weights, t, rot, off = _setup(seed, depth)
    b = int(bones[0, 0])
    acc, wb = split_blend(vox, bones, weights, rot, off, b)
    racc, rwb = ref.ref_split_blend(vox.tolist(), bones.tolist(), weights.tolist(),
                                    rot.tolist(), off.tolist(), b)
    assert acc.tolist() == racc and wb.tolist() == rwb
    target = np.unique(rng.integers(0, 1 << depth, size=(3000, 3)), axis=0)
    moved = sc.skin_voxels(vox, bones, weights, t, joints)
    target = np.vstack([target, moved[::3]])              # plenty of hits
    target = np.unique(target[(target >= 0).all(1) & (target < 1 << depth).all(1)], axis=0)
    table = cell_table(morton_codes(target))
    keys = np.zeros(4096, dtype=np.int64)
    tags = np.zeros(4096, dtype=np.int64)
    tset = {tuple(v) for v in target.tolist()}
    for tag, bone in enumerate((b, int(bones[5, 1]), 0), start=1):
        acc, wb = split_blend(vox, bones, weights, rot, off, bone)
        got = bone_score(vox, acc, wb, rot[bone], off[bone], depth, table, keys, tags, tag)
        want = ref.ref_bone_score(vox.tolist(), acc.tolist(), wb.tolist(), rot[bone].tolist(),
                                  off[bone].tolist(), depth, tset)
        assert got == want


def test_score_agrees_with_decoder_skinning():
    depth = 8
    rng, vox, joints, bones, weights, t, rot, off = _setup(7, depth, 2000)
    moved = sc.skin_voxels(vox, bones, weights, t, joints)
    inside = moved[((moved >= 0) & (moved < 1 << depth)).all(axis=1)]
    cells = {tuple(v) for v in inside.tolist()}
    target = np.array(sorted(cells)[::2])
    table = cell_table(morton_codes(target))
    b = 3
    acc, wb = split_blend(vox, bones, weights, rot, off, b)
    keys = np.zeros(8192, dtype=np.int64)
    tags = np.zeros(8192, dtype=np.int64)
    got = bone_score(vox, acc, wb, rot[b], off[b], depth, table, keys, tags, 1)
    assert got == len(cells) - 2 * len(target)

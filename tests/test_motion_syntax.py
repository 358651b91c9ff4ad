"""Key-skeleton and bone-motion syntax: round trips, and hostile bytes -> CorruptStreamError."""
import numpy as np
import pytest
from _motion_body import random_transforms

from pccodec.errors import CorruptStreamError
from pccodec.motion import skinning_common as sc
from pccodec.motion.motion_syntax import (read_bone_motion, read_key_skeleton,
                                          write_bone_motion, write_key_skeleton)


def _transforms(rng, spread=0.1, trans=400):
    return random_transforms(rng, spread, trans)


@pytest.mark.parametrize("seed", range(4))
def test_key_skeleton_round_trip(seed):
    rng = np.random.default_rng(seed)
    depth = [10, 21, 1, 12][seed]
    j = rng.integers(0, 1 << depth, size=(20, 3))
    data = write_key_skeleton(j)
    assert np.array_equal(read_key_skeleton(data, depth), j)


def test_bone_motion_round_trip_and_differential_gain():
    rng = np.random.default_rng(1)
    prev = None
    t = _transforms(rng)
    sizes = []
    for _ in range(5):
        data = write_bone_motion(t, prev)
        assert np.array_equal(read_bone_motion(data, prev), t)
        # Decoding against the wrong previous frame gives a different answer, not the same one.
        if prev is not None:
            try:
                assert not np.array_equal(read_bone_motion(data, None), t)
            except CorruptStreamError:
                pass
        sizes.append(len(data))
        prev = t
        step = np.zeros((20, 7), dtype=np.int64)
        step[:, :4] = rng.integers(-20, 21, size=(20, 4))
        step[:, 4:] = rng.integers(-3, 4, size=(20, 3))
        t = np.clip(prev + step, -sc.QUAT_ONE, None)
        t[:, 0] = np.clip(t[:, 0], 0, sc.QUAT_ONE)
        t[:, 1:4] = np.clip(t[:, 1:4], -sc.QUAT_ONE, sc.QUAT_ONE)
    # Small changes in time code smaller than the first frame against the identity.
    assert max(sizes[1:]) < sizes[0]


def test_extreme_bone_motion_round_trips():
    t = sc.identity_transforms()
    t[:, 0] = 0
    t[:, 1] = -sc.QUAT_ONE
    t[:, 4:] = -sc.TRANS_MAX
    t[::2, 4:] = sc.TRANS_MAX
    data = write_bone_motion(t, None)
    assert np.array_equal(read_bone_motion(data, None), t)
    back = sc.identity_transforms()
    back[:, 4:] = sc.TRANS_MAX
    assert np.array_equal(read_bone_motion(write_bone_motion(back, t), t), back)


def test_truncated_payloads_are_corrupt():
    rng = np.random.default_rng(2)
    data = write_bone_motion(_transforms(rng), None)
    for cut in (0, 1, len(data) // 2):
        with pytest.raises(CorruptStreamError):
            read_bone_motion(data[:cut], None)
    skel = write_key_skeleton(rng.integers(0, 1024, size=(20, 3)))
    for cut in (0, 3):
        with pytest.raises(CorruptStreamError):
            read_key_skeleton(skel[:cut], 10)


def test_off_grid_skeleton_is_corrupt():
    j = np.full((20, 3), 900)
    data = write_key_skeleton(j)
    with pytest.raises(CorruptStreamError, match="off the"):
        read_key_skeleton(data, 9)


def test_random_bytes_never_crash():
    rng = np.random.default_rng(3)
    prev = _transforms(rng)
    for n in range(300):
        data = rng.integers(0, 256, size=int(rng.integers(0, 80))).astype(np.uint8).tobytes()
        for reader in (lambda d: read_bone_motion(d, prev), lambda d: read_bone_motion(d, None),
                       lambda d: read_key_skeleton(d, 10)):
            try:
                out = reader(data)
            except CorruptStreamError:
                continue
            # Whatever decodes is legal.
            if out.shape == (20, 7):
                assert sc.transform_problem(out) is None
            else:
                assert out.min() >= 0 and out.max() < 1024


def test_flipped_bits_are_caught_or_legal():
    rng = np.random.default_rng(4)
    t = _transforms(rng)
    data = bytearray(write_bone_motion(t, None))
    caught = 0
    for i in range(len(data) * 8):
        d = bytearray(data)
        d[i // 8] ^= 1 << (i % 8)
        try:
            out = read_bone_motion(bytes(d), None)
            assert sc.transform_problem(out) is None
        except CorruptStreamError:
            caught += 1
    assert caught > 0

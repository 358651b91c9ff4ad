"""Bone motion on steps (bitstream 1.6, TOOL_MOTION_STEPS): x, y, z and t on a lattice the
encoder chooses for the grid, w derived from x, y, z by an exact integer square root."""
import math

import numpy as np
import pytest
from _motion_body import random_transforms

import pccodec
from pccodec.bitstream import ids
from pccodec.errors import CorruptStreamError
from pccodec.motion import motion_estimation as me
from pccodec.motion import motion_syntax as ms
from pccodec.motion import skinning_common as sc
from pccodec.ply import read_ply


def _random_rotations(rng, n, spread):
    out = []
    for _ in range(n):
        axis = rng.normal(size=3)
        angle = rng.uniform(-spread, spread)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        k /= np.linalg.norm(axis)
        out.append(np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k)
    return np.stack(out)


def _lattice_motion(rng, steps, depth=10, spread=1.0):
    joints = rng.integers(0, 1 << depth, size=(20, 3))
    rots = _random_rotations(rng, 20, spread)
    shifts = rng.normal(0, 30, size=(20, 3))
    return me.quantise_transforms(rots, shifts, joints, steps), rots, shifts, joints


def test_derived_w_is_the_floor_square_root():
    rng = np.random.default_rng(0)
    one2 = sc.QUAT_ONE * sc.QUAT_ONE
    for _ in range(2000):
        x, y, z = (int(v) for v in rng.integers(-sc.QUAT_ONE, sc.QUAT_ONE + 1, size=3))
        w = sc.derived_w(x, y, z)
        n = one2 - x * x - y * y - z * z
        assert w == 0 if n <= 0 else w * w <= n < (w + 1) * (w + 1)


@pytest.mark.parametrize("depth", [7, 9, 10, 12])     # from 12 on: full precision
def test_quantised_motion_lies_on_the_lattice_and_moves_little(depth):
    rng = np.random.default_rng(depth)
    steps = me.motion_steps(depth)
    t, rots, shifts, joints = _lattice_motion(rng, steps, depth)
    rs, ts = steps
    assert sc.transform_problem(t) is None
    assert not np.any(t[:, 1:4] % (1 << rs)) and not np.any(t[:, 4:] % (1 << ts))
    assert all(t[b, 0] == sc.derived_w(*t[b, 1:4].tolist()) for b in range(20))
    # What the lattice costs: points within half the grid of a pivot move at most ~1/4 voxel
    # more than the unquantised map would move them (rotation ~0.22, translation 1/8).
    piv = joints[[0] + list(sc.PARENTS[1:])].astype(np.float64)
    pts = rng.normal(size=(200, 3))
    pts *= (1 << (depth - 1)) / np.linalg.norm(pts, axis=1, keepdims=True)
    for b in range(20):
        q = t[b, :4].astype(np.float64)
        w, x, y, z = q / np.linalg.norm(q)
        r_q = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        p = pts + piv[b]
        exact = p @ rots[b].T + shifts[b]
        coded = (p - piv[b]) @ r_q.T + piv[b] + t[b, 4:] / 16.0
        assert np.abs(coded - exact).max() < 0.3


def test_steps_stay_legal_on_the_smallest_grids():
    for depth in range(0, 22):
        rs, ts = me.motion_steps(depth)
        assert 0 <= rs <= ms.MOTION_SHIFT_MAX and 0 <= ts <= ms.MOTION_SHIFT_MAX
        t = _lattice_motion(np.random.default_rng(depth), (rs, ts), depth=max(depth, 1))[0]
        assert np.array_equal(ms.read_bone_motion(ms.write_bone_motion(t, None, (rs, ts)),
                                                  None, steps=True), t)


def test_steps_round_trip_and_save_bytes():
    rng = np.random.default_rng(1)
    for steps in [(0, 0), (2, 2), (5, 2), (ms.MOTION_SHIFT_MAX, ms.MOTION_SHIFT_MAX)]:
        prev = None
        for _ in range(4):
            t = _lattice_motion(rng, steps, spread=0.3)[0]
            data = ms.write_bone_motion(t, prev, steps)
            assert np.array_equal(ms.read_bone_motion(data, prev, steps=True), t)
            prev = t
    # the same motion costs fewer bytes on steps than at full precision (w derived, x, y, z
    # and t in coarser steps)
    t = _lattice_motion(rng, (4, 2), spread=0.3)[0]
    assert len(ms.write_bone_motion(t, None, (4, 2))) < 0.8 * len(ms.write_bone_motion(t, None))


def test_a_w_off_its_derived_value_round_trips():
    t = _lattice_motion(np.random.default_rng(2), (2, 2))[0]
    t[3, 0] = max(0, t[3, 0] - 5)                  # any legal w may be sent, at a cost
    assert np.array_equal(ms.read_bone_motion(ms.write_bone_motion(t, None, (2, 2)), None,
                                              steps=True), t)


def test_writer_refuses_motion_off_the_lattice():
    t = _lattice_motion(np.random.default_rng(3), (3, 2))[0]
    t[0, 1] += 1
    with pytest.raises(ValueError, match="lattice"):
        ms.write_bone_motion(t, None, (3, 2))
    with pytest.raises(ValueError, match="steps"):
        ms.write_bone_motion(t, None, (ms.MOTION_SHIFT_MAX + 1, 0))


def _payload(values):
    w = ms._Writer(ms.MOTION_STEPS_GROUPS)
    for group, v, signed in values:
        (w.sint if signed else w.uint)(group, v)
    return w.finish()


def test_hostile_steps_payloads_are_corrupt():
    g = ms.MOTION_GROUP_STEPS
    with pytest.raises(CorruptStreamError, match="steps"):
        ms.read_bone_motion(_payload([(g, ms.MOTION_SHIFT_MAX + 1, False), (g, 0, False)]),
                            None, steps=True)
    # x = (QUAT_ONE / 2^4 + 1) << 4 is beyond QUAT_ONE: rejected before w is derived
    big = [(g, 4, False), (g, 0, False), (1, sc.QUAT_ONE // 16 + 1, True)]
    with pytest.raises(CorruptStreamError, match="QUAT_ONE"):
        ms.read_bone_motion(_payload(big + [(f, 0, True) for f in range(7)] * 20), None,
                            steps=True)
    # w = derived + residual < 0
    neg = [(g, 0, False), (g, 0, False)] + [(1, 0, True), (2, 0, True), (3, 0, True),
                                            (0, -sc.QUAT_ONE - 1, True)]
    with pytest.raises(CorruptStreamError):
        ms.read_bone_motion(_payload(neg + [(f, 0, True) for f in range(7)] * 20), None,
                            steps=True)
    data = ms.write_bone_motion(_lattice_motion(np.random.default_rng(4), (2, 2))[0], None,
                                (2, 2))
    for cut in (0, 1, len(data) // 2):
        with pytest.raises(CorruptStreamError):
            ms.read_bone_motion(data[:cut], None, steps=True)


def test_random_and_flipped_steps_payloads_are_caught_or_legal():
    rng = np.random.default_rng(5)
    prev = random_transforms(rng, 0.1, 400)
    for _ in range(300):
        data = rng.integers(0, 256, size=int(rng.integers(0, 80))).astype(np.uint8).tobytes()
        try:
            out = ms.read_bone_motion(data, prev, steps=True)
        except CorruptStreamError:
            continue
        assert sc.transform_problem(out) is None
    data = ms.write_bone_motion(_lattice_motion(rng, (3, 2))[0], None, (3, 2))
    caught = 0
    for i in range(len(data) * 8):
        d = bytearray(data)
        d[i // 8] ^= 1 << (i % 8)
        try:
            assert sc.transform_problem(ms.read_bone_motion(bytes(d), None, steps=True)) is None
        except CorruptStreamError:
            caught += 1
    assert caught > 0


def _motion_bytes(path):
    with pccodec.open(path) as r:
        return sum(len(r.frame_chunks(i).chunks[ids.CHUNK_BONE_MOTION].payload)
                   for i in range(1, len(r)))


@pytest.mark.parametrize("tolerance", [0, 1.8])
def test_stream_with_steps_halves_the_motion_and_decodes(small_walk, tmp_path, tolerance):
    kw = dict(skeleton=small_walk.skeleton_path, gop_threshold=1, geometry_only=True,
              tolerance=tolerance)
    pccodec.encode(small_walk.ply_paths, tmp_path / "on.spc", **kw)
    pccodec.encode(small_walk.ply_paths, tmp_path / "off.spc", motion_steps=False, **kw)
    assert _motion_bytes(tmp_path / "on.spc") < 0.7 * _motion_bytes(tmp_path / "off.spc")
    with pccodec.open(tmp_path / "off.spc") as r:
        assert not r.header.tools & ids.TOOL_MOTION_STEPS and r.version < (1, 6)
    with pccodec.open(tmp_path / "on.spc") as r:
        assert r.version == (1, 6) and r.header.tools & ids.TOOL_MOTION_STEPS
        frames = [f.voxels.copy() for f in r]
        if not tolerance:
            for v, p in zip(frames, small_walk.ply_paths):
                assert len(v) == len(np.unique(read_ply(p).positions, axis=0))
        # random access replays the GOP's motion on steps: any frame alone is the same frame
        for i in range(len(r) - 1, -1, -1):
            assert np.array_equal(r[i].voxels, frames[i])


def test_steps_need_skeleton_motion(small_walk, tmp_path):
    pccodec.encode(small_walk.ply_paths, tmp_path / "none.spc", motion="none",
                   geometry_only=True)
    with pccodec.open(tmp_path / "none.spc") as r:
        assert not r.header.tools & ids.TOOL_MOTION_STEPS

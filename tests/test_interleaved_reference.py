"""Interleaved references (bitstream 1.6, TOOL_INTERLEAVED_REFERENCE): each predicted frame is
predicted from the frame two before it, so a GOP is two chains that decode side by side."""
import numpy as np
import pytest

import pccodec
from pccodec.bitstream import ids
from pccodec.errors import InputError
from pccodec.ply import read_ply


@pytest.fixture(scope="module")
def interleaved(small_walk, tmp_path_factory):
    path = tmp_path_factory.mktemp("il") / "i.spc"
    s = pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                       gop_threshold=1, reference="interleaved", threads=2)
    return path, s


def test_frames_refer_two_back_and_decode_losslessly(small_walk, interleaved):
    path, s = interleaved
    assert [r.frame_type for r in s.reports] == [ids.FRAME_KEY] + [ids.FRAME_PREDICTED] * 3
    with pccodec.open(path) as r:
        assert r.version == (1, 6)
        assert r.header.tools & ids.TOOL_INTERLEAVED_REFERENCE
        assert r.header.tools & ids.TOOL_PREVIOUS_REFERENCE
        # frames 1 and 2 from the key frame, frame 3 from frame 1: the chains 0-2, 0-1-3
        assert [r.frame_info(i)["ref"] for i in range(len(r))] == [0, 0, 0, 1]
        for f, p in zip(r, small_walk.ply_paths):
            src = read_ply(p)
            order = np.lexsort(src.positions.T[::-1])
            mine = np.lexsort(f.positions.T[::-1])
            assert np.array_equal(f.positions[mine], np.unique(src.positions, axis=0))
            assert np.array_equal(f.colours[mine], src.colours[order])


def test_threads_random_access_and_ranges_give_the_same_frames(interleaved):
    path, _ = interleaved
    with pccodec.open(path) as r:
        frames = [(f.voxels.copy(), f.colours.copy()) for f in r]
    with pccodec.open(path, threads=2) as r:
        for (v, c), f in zip(frames, r):
            assert np.array_equal(f.voxels, v) and np.array_equal(f.colours, c)
        for i in (3, 2, 1, 3, 0):
            f = r[i]
            assert np.array_equal(f.voxels, frames[i][0])
            assert np.array_equal(f.colours, frames[i][1])
        got = list(r.frames(2, 4))
        assert [f.index for f in got] == [2, 3]
        assert all(np.array_equal(f.voxels, frames[f.index][0]) for f in got)


def test_interleaved_costs_a_little_more_than_the_frame_before(small_walk, interleaved,
                                                               tmp_path):
    path, s = interleaved
    prev = pccodec.encode(small_walk.ply_paths, tmp_path / "p.spc",
                          skeleton=small_walk.skeleton_path, gop_threshold=1,
                          reference="previous", threads=2)
    key = pccodec.encode(small_walk.ply_paths, tmp_path / "k.spc",
                         skeleton=small_walk.skeleton_path, gop_threshold=1, threads=2,
                         reference="key")
    # frame 2 is two frames from its reference either way, frame 3 is nearer than the key's
    bits = [sum(r.bytes.values()) for r in s.reports]
    key_bits = [sum(r.bytes.values()) for r in key.reports]
    assert bits[3] < key_bits[3]
    assert prev.bytes < s.bytes


def test_interleaved_is_for_lossless_geometry(small_walk, tmp_path):
    with pytest.raises(InputError, match="interleaved is for lossless"):
        pccodec.encode(small_walk.ply_paths, tmp_path / "x.spc", reference="interleaved",
                       tolerance=1, skeleton=small_walk.skeleton_path)
    with pytest.raises(InputError, match="reference must be"):
        pccodec.encode(small_walk.ply_paths, tmp_path / "x.spc", reference="two")

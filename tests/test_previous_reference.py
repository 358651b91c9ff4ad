"""Frames predicted from the frame before them (TOOL_PREVIOUS_REFERENCE, bitstream 1.4)."""
import numpy as np
import pytest

import pccodec
from pccodec.bitstream import ids
from pccodec.bitstream.syntax import SequenceHeader, read_sequence_header, write_sequence_header
from pccodec.errors import CorruptStreamError, InputError
from pccodec.ply import read_ply


def _sorted(p, c):
    order = np.lexsort(p.T[::-1])
    return p[order], c[order]


def test_tool_is_unknown_before_version_1_4():
    h = SequenceHeader(2, 30, 1, 10, (0.0, 0.0, 0.0), 1.0, ids.COLOUR_NONE,
                       ids.TOOL_PREDICTED_FRAMES | ids.TOOL_PREVIOUS_REFERENCE,
                       ids.SKELETON_NONE)
    data = write_sequence_header(h)
    assert read_sequence_header(data, minor=4).tools & ids.TOOL_PREVIOUS_REFERENCE
    with pytest.raises(CorruptStreamError, match="needs 1.4"):
        read_sequence_header(data, minor=3)
    alone = SequenceHeader(2, 30, 1, 10, (0.0, 0.0, 0.0), 1.0, ids.COLOUR_NONE,
                           ids.TOOL_PREVIOUS_REFERENCE, ids.SKELETON_NONE)
    with pytest.raises(CorruptStreamError, match="tools"):
        read_sequence_header(write_sequence_header(alone), minor=4)


@pytest.fixture(scope="module")
def chained(small_walk, tmp_path_factory):
    path = tmp_path_factory.mktemp("prev") / "p.spc"
    s = pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                       gop_threshold=1, reference="previous")
    with pccodec.open(path) as r:
        frames = [(f.voxels.copy(), f.colours.copy()) for f in r]
    return path, s, frames


def test_chained_stream_is_lossless_and_refers_to_the_frame_before(small_walk, chained):
    path, s, frames = chained
    assert [r.frame_type for r in s.reports] == [ids.FRAME_KEY] + [ids.FRAME_PREDICTED] * 3
    with pccodec.open(path) as r:
        assert r.version == (1, 6) and r.header.tools & ids.TOOL_PREVIOUS_REFERENCE
        assert r.header.tools & ids.TOOL_CONTEXT_CARRY
        assert [r.frame_info(i)["ref"] for i in range(len(r))] == [0, 0, 1, 2]
        # each predicted frame carries the skeleton the next one's motion refers to
        assert all(ids.CHUNK_SKELETON in r.frame_chunks(i).chunks for i in range(4))
        for f, p in zip(r, small_walk.ply_paths):
            src = read_ply(p)
            a, b = _sorted(src.positions, src.colours), _sorted(f.positions, f.colours)
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


@pytest.mark.parametrize("threads", [1, 3])
def test_chained_random_access_and_threads_match_a_serial_decode(chained, threads):
    path, _, frames = chained
    with pccodec.open(path, threads=threads) as r:
        assert all(np.array_equal(f.voxels, frames[i][0])
                   and np.array_equal(f.colours, frames[i][1]) for i, f in enumerate(r))
        for start in (1, 2, 3):
            got = list(r.frames(start, 4))
            assert all(np.array_equal(f.voxels, frames[start + k][0])
                       and np.array_equal(f.colours, frames[start + k][1])
                       for k, f in enumerate(got))
    with pccodec.open(path) as r:
        for order in ([3, 1, 2, 0], [2, 3], [1, 1, 3]):
            for i in order:
                f = r[i]
                assert np.array_equal(f.voxels, frames[i][0])
                assert np.array_equal(f.colours, frames[i][1])


def test_chained_lossy_colour_predicts_from_decoded_colours(small_walk, tmp_path, monkeypatch):
    """With lossy colour the encoder must hand the next frame the colours the decoder will
    hold, not the input's: both sides' references are recorded and compared."""
    from pccodec.sequence_common import ReferencePredictor
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    init = ReferencePredictor.__init__

    def record(self, voxels, colours, joints_q, depth, geometry_state=None):
        seen.append((voxels.copy(), colours.copy()))
        init(self, voxels, colours, joints_q, depth, geometry_state)
    monkeypatch.setattr(ReferencePredictor, "__init__", record)
    path = tmp_path / "c.spc"
    pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                   gop_threshold=1, reference="previous", colour="lossy", colour_qp=24)
    encoder_side, seen[:] = list(seen), []
    with pccodec.open(path) as r:
        decoded = [f.colours.copy() for f in r]
    assert len(encoder_side) == len(seen) == 4          # the key frame and three successors
    for (ev, ec), (dv, dc), out in zip(encoder_side, seen, decoded):
        assert np.array_equal(ev, dv) and np.array_equal(ec, dc) and np.array_equal(dc, out)
    src = read_ply(small_walk.ply_paths[1]).colours
    assert not np.array_equal(np.sort(src, axis=0), np.sort(decoded[1], axis=0))   # lossy


def test_previous_reference_needs_lossless_geometry(small_walk, tmp_path):
    with pytest.raises(InputError, match="lossless geometry"):
        pccodec.encode(small_walk.ply_paths, tmp_path / "t.spc", tolerance=1,
                       skeleton=small_walk.skeleton_path, reference="previous")
    with pytest.raises(InputError, match="reference"):
        pccodec.encode(small_walk.ply_paths, tmp_path / "t.spc", reference="second")


def test_key_references_write_the_same_stream_as_before(small_walk, tmp_path):
    """reference='key' (the default before presets) keeps version 1.0 streams where no 1.1+
    tool is used."""
    s = pccodec.encode(small_walk.ply_paths, tmp_path / "k.spc", gop_threshold=1,
                       skeleton=small_walk.skeleton_path, geometry_only=True, block_motion=False,
                       context_carry=False, motion_steps=False, reference="key")
    with pccodec.open(tmp_path / "k.spc") as r:
        assert r.version == (1, 0) and not r.header.tools & ids.TOOL_PREVIOUS_REFERENCE
        assert [r.frame_info(i)["ref"] for i in range(len(r))] == [0] * len(s.reports)

"""Block motion (bitstream 1.3): the encoder's search kernel against its plain-Python reference,
the block_motion() syntax against hostile payloads, the decoder's application, and streams."""
import numpy as np
import pytest

import pccodec
from pccodec.bitstream import ids
from pccodec.bitstream.syntax import SequenceHeader, read_sequence_header, write_sequence_header
from pccodec.errors import CorruptStreamError, InputError, LimitExceededError
from pccodec.motion.block_motion import apply_block_motion, block_index
from pccodec.motion.block_search import (offset_order, search_block_offsets,
                                         search_block_offsets_reference)
from pccodec.motion.motion_syntax import (MAX_MOTION_BLOCKS, read_block_motion,
                                          write_block_motion)
from pccodec.motion.reference import ref_read_block_motion


@pytest.mark.parametrize("seed", range(12))
def test_search_kernel_matches_reference(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    base = rng.integers(0, 64, (n, 3))
    # The target: part of the prediction shifted, plus noise (on-grid voxels only).
    target = np.concatenate([base + rng.integers(-2, 3, (1, 3)), rng.integers(0, 64, (n // 3 + 1, 3))])
    target = np.unique(target[(target >= 0).all(1)], axis=0)
    pred = np.unique(base, axis=0)
    b = int(rng.integers(2, 5))
    r = int(rng.integers(1, min(4, 1 << b) + 1))
    g = int(rng.integers(0, 4))
    got = search_block_offsets(pred, target, b, r, g)
    assert np.array_equal(got, search_block_offsets_reference(pred, target, b, r, g))
    assert len(got) == block_index(pred, b)[0] and np.abs(got).max() <= r


@pytest.mark.parametrize("radius, n, box", [(3, 6000, 32), (9, 1500, 24)])
def test_search_kernel_dense_blocks(radius, n, box):
    """Blocks full enough that the kernel's packed counters are emptied many times, and radii
    whose z window spans several 7-bit chunks."""
    rng = np.random.default_rng(radius)
    pred = np.unique(rng.integers(0, box, (n, 3)), axis=0)
    target = np.unique(np.concatenate([pred[rng.random(len(pred)) < 0.6] + [2, -1, 3],
                                       rng.integers(0, box + 8, (n // 2, 3))]), axis=0)
    target = target[(target >= 0).all(1)]
    got = search_block_offsets(pred, target, 4, radius, 0)
    assert np.array_equal(got, search_block_offsets_reference(pred, target, 4, radius, 0))


def test_search_finds_a_shifted_block_and_zero_wins_ties():
    pred = np.array([[x, y, 5] for x in range(16) for y in range(4, 16)])
    got = search_block_offsets(pred, pred + [1, -2, 0], 4, 2, 1)
    assert got.tolist() == [[1, -2, 0]]
    assert search_block_offsets(pred, pred, 4, 2, 1).tolist() == [[0, 0, 0]]
    assert offset_order(1)[0].tolist() == [0, 0, 0] and len(offset_order(2)) == 125


def test_apply_moves_blocks_merges_and_drops_off_grid():
    vox = np.array([[0, 0, 0], [1, 0, 0], [4, 0, 0], [5, 0, 0]])
    col = np.array([[10, 10, 10], [20, 20, 20], [30, 30, 30], [41, 41, 41]], dtype=np.uint8)
    # blocks of 4: cell (0,0,0) holds the first two voxels, cell (1,0,0) the others
    out, c = apply_block_motion(vox, col, np.array([[-1, 0, 0], [-3, 0, 0]]), 2, 3)
    # (0,0,0) moves off the grid; (1,0,0) -> (0,0,0); (4,0,0) -> (1,0,0); (5,0,0) -> (2,0,0)
    assert out.tolist() == [[0, 0, 0], [1, 0, 0], [2, 0, 0]]
    assert c.tolist() == [[20, 20, 20], [30, 30, 30], [41, 41, 41]]
    out, c = apply_block_motion(vox, col, np.array([[0, 0, 0], [-4, 0, 0]]), 2, 3)
    assert out.tolist() == [[0, 0, 0], [1, 0, 0]]                   # duplicates merge
    assert c.tolist() == [[20, 20, 20], [31, 31, 31]]               # (10+30+1)//2, (20+41+1)//2


def test_syntax_round_trip_and_empty_payload(rng):
    offs = rng.integers(-3, 4, (500, 3))
    data = write_block_motion(offs, 4, 3)
    log2, got = read_block_motion(data, lambda b: 500 if b == 4 else -1)
    assert log2 == 4 and np.array_equal(got, offs)
    assert write_block_motion(np.zeros((7, 3)), 4, 2) == b""
    assert read_block_motion(b"", lambda b: 7)[0] == 0


def _forged(log2: int, radius: int, offsets) -> bytes:
    """A block_motion() payload with any field values (the writer refuses illegal ones)."""
    from pccodec.motion import motion_syntax as ms
    w = ms._Writer(ms.BLOCK_GROUPS)
    w.uint(ms.BLOCK_GROUP_PARAM, log2)
    w.uint(ms.BLOCK_GROUP_PARAM, radius)
    for o in offsets:
        for a in range(3):
            w.sint(ms.BLOCK_GROUP_OFFSET[a], int(o[a]))
    return w.finish()


@pytest.mark.parametrize("seed", range(20))
def test_reader_kernel_matches_reference(seed):
    """The offsets kernel of read_block_motion against its plain-Python twin, on valid payloads
    and on the same payloads forged, cut or flipped: equal offsets, or both refuse."""
    rng = np.random.default_rng(seed)
    n, radius = int(rng.integers(1, 300)), int(rng.integers(1, 6))
    offs = rng.integers(-radius, radius + 1, (n, 3)) * (rng.random((n, 1)) < 0.4)
    data = bytearray(_forged(int(rng.integers(2, 9)), radius, offs))
    damage = seed % 5
    if damage == 1:
        data = data[: int(rng.integers(1, len(data) + 1))]
    elif damage == 2:
        pos = int(rng.integers(0, len(data)))
        data[pos] ^= 1 << int(rng.integers(0, 8))
    elif damage == 3:
        data = _forged(4, radius, offs + rng.integers(-2, 3, (n, 3)))
    elif damage == 4:                                     # an offset too long to be legal
        offs[int(rng.integers(0, n)), int(rng.integers(0, 3))] = 40
        data = _forged(4, radius, offs)
    log2, rad, want, problem = ref_read_block_motion(bytes(data), n)
    if problem is None:
        got_log2, got = read_block_motion(bytes(data), lambda b: n)
        assert got_log2 == log2 and got.tolist() == want
    else:
        reason = {"integer too long": "longer than", "offset beyond the radius": "exceeds",
                  "parameters out of range": "out of range", "truncated": "truncated"}
        with pytest.raises(CorruptStreamError, match=reason[problem]):
            read_block_motion(bytes(data), lambda b: n)
    if damage == 0:
        assert problem is None and want == offs.tolist()


@pytest.mark.parametrize("case", ["radius", "log2", "radius0", "truncated", "count", "garbage"])
def test_hostile_payloads_raise(case, rng):
    offs = rng.integers(-2, 3, (300, 3))
    data = write_block_motion(offs, 4, 2)
    count = lambda b: 300                                            # noqa: E731
    if case == "radius":
        data = _forged(4, 1, offs)                                   # offsets beyond the radius
    elif case == "log2":
        data = _forged(9, 1, [])
    elif case == "radius0":
        data = _forged(4, 0, [])
    elif case == "truncated":
        data = data[: len(data) // 3]
    elif case == "count":
        count = lambda b: MAX_MOTION_BLOCKS + 1                     # noqa: E731
    else:
        data = bytes(rng.integers(0, 256, 200, dtype=np.uint8))
    with pytest.raises(LimitExceededError if case == "count" else CorruptStreamError):
        read_block_motion(data, count)


def test_tool_is_unknown_before_version_1_3():
    h = SequenceHeader(2, 30, 1, 10, (0.0, 0.0, 0.0), 1.0, ids.COLOUR_NONE,
                       ids.TOOL_PREDICTED_FRAMES | ids.TOOL_BLOCK_MOTION, ids.SKELETON_NONE)
    data = write_sequence_header(h)
    assert read_sequence_header(data, minor=3).tools & ids.TOOL_BLOCK_MOTION
    with pytest.raises(CorruptStreamError, match="needs 1.3"):
        read_sequence_header(data, minor=2)


def test_streams_with_block_motion(small_walk, tmp_path, monkeypatch):
    from pccodec import sequence_encoder
    # The 8-bit test body is small: let a block move for any gain, so that offsets are coded.
    sizes_searched = []

    def any_gain(p, t, b, r):
        sizes_searched.append(b)
        return search_block_offsets(p, t, b, r, 1)
    monkeypatch.setattr(sequence_encoder, "search_block_offsets", any_gain)
    kw = dict(skeleton=small_walk.skeleton_path, gop_threshold=1, geometry_only=True,
              context_carry=False, motion_steps=False,
              reference="key")                            # the versions block motion writes
    n = len(small_walk.ply_paths) - 1                      # predicted frames of one GOP
    lossless = pccodec.encode(small_walk.ply_paths, tmp_path / "l.spc", **kw)
    lossy = pccodec.encode(small_walk.ply_paths, tmp_path / "t.spc", tolerance=1, **kw)
    small = pccodec.encode(small_walk.ply_paths, tmp_path / "s.spc", block_size=8, **kw)
    # by default lossless blocks are 32³, lossy ones 16³ (docs/motion-prediction.md §7)
    assert sizes_searched == [5] * n + [4] * n + [3] * n
    plain = pccodec.encode(small_walk.ply_paths, tmp_path / "p.spc", block_motion=False, **kw)
    assert len(sizes_searched) == 3 * n
    with pccodec.open(tmp_path / "p.spc") as r:
        assert r.version == (1, 0) and not r.header.tools & ids.TOOL_BLOCK_MOTION
    for s, path in ((lossless, "l.spc"), (lossy, "t.spc"), (small, "s.spc")):
        with pccodec.open(tmp_path / path) as r:
            assert r.version == (1, 3) and r.header.tools & ids.TOOL_BLOCK_MOTION
            sizes = [len(r.frame_chunks(i).chunks[ids.CHUNK_BLOCK_MOTION].payload)
                     for i in range(1, len(r))]
            assert max(sizes) > 0                                    # offsets were coded
            frames = [f.voxels.copy() for f in r]
            again = [r[i].voxels for i in range(len(r) - 1, -1, -1)][::-1]
            assert all(np.array_equal(a, b) for a, b in zip(frames, again))
    # lossless with block motion still reproduces the input exactly
    for path in ("l.spc", "s.spc"):
        with pccodec.open(tmp_path / path) as r, pccodec.open(tmp_path / "p.spc") as p:
            for a, b in zip(r, p):
                assert np.array_equal(a.voxels, b.voxels)
    assert lossless.reports[1].residual_voxels < plain.reports[1].residual_voxels
    with pytest.raises(InputError, match="block_size"):
        pccodec.encode(small_walk.ply_paths, tmp_path / "x.spc", block_size=64, **kw)


def test_block_numbering_does_not_depend_on_voxel_order(rng):
    from pccodec.morton import morton_codes
    vox = np.unique(rng.integers(0, 200, (3000, 3)), axis=0)
    vox = vox[np.argsort(morton_codes(vox))]                        # Morton order (one pass)
    perm = rng.permutation(len(vox))                                 # any order (sorts)
    n, idx = block_index(vox, 4)
    n2, idx2 = block_index(vox[perm], 4)
    assert n == n2 and np.array_equal(idx2, idx[perm])
    assert idx[0] == 0 and idx[-1] == n - 1 and np.all(np.diff(idx) >= 0)

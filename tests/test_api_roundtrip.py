"""End-to-end behaviour of pccodec.encode / pccodec.open on small data."""
import numpy as np
import pytest

import pccodec
from pccodec.bitstream import ids
from pccodec.errors import BitstreamError, InputError
from pccodec.ply import read_ply


def _sorted(p, c=None):
    o = np.lexsort(np.asarray(p).T[::-1])
    return (np.asarray(p)[o], None if c is None else np.asarray(c)[o])


def _blob(rng, n=2000, shift=0):
    pos = np.round(rng.normal(64, 12, size=(n, 3))) + shift
    pos = np.unique(np.clip(pos, 0, 127), axis=0)
    col = rng.integers(0, 256, size=pos.shape, dtype=np.uint8)
    return pos, col


def test_lossless_arrays_with_colour(tmp_path, rng):
    frames = [_blob(rng, shift=s) for s in range(3)]
    s = pccodec.encode(frames, tmp_path / "a.spc", intra_only=True)
    assert s.input_points == sum(len(f[0]) for f in frames)
    assert s.bits_per_point == pytest.approx(8 * (tmp_path / "a.spc").stat().st_size
                                             / s.input_points)
    with pccodec.open(tmp_path / "a.spc") as r:
        assert len(r) == 3 and r.fps == 30
        for (p, c), f in zip(frames, r):
            a, b = _sorted(p, c), _sorted(f.positions, f.colours)
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_duplicates_merge_and_float_input(tmp_path, rng):
    pos = rng.uniform(-1, 1, size=(3000, 3))
    pos = np.concatenate([pos, pos[:100]])
    col = rng.integers(0, 256, size=pos.shape, dtype=np.uint8)
    s = pccodec.encode([(pos, col)], tmp_path / "f.spc", bits=6)
    assert s.grid.bits == 6 and "6-bit" in s.grid.reason
    f = pccodec.open(tmp_path / "f.spc")[0]
    assert len(f) == len(np.unique(s.grid.quantise(pos), axis=0))
    # every decoded point is within half a voxel (per axis) of some input point
    step = s.grid.voxel_size
    assert np.abs(f.positions.min(0) - pos.min(0)).max() <= step / 2 + 1e-9


def test_zero_point_and_single_point_frames(tmp_path):
    frames = [np.zeros((0, 3)), np.array([[5.0, 6.0, 7.0]]), np.zeros((0, 3))]
    pccodec.encode(frames, tmp_path / "z.spc")
    with pccodec.open(tmp_path / "z.spc") as r:
        got = [f.positions.tolist() for f in r]
    assert got == [[], [[5.0, 6.0, 7.0]], []]


def test_random_access_equals_sequential(small_walk, tmp_path):
    path = tmp_path / "w.spc"
    s = pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                       gop_threshold=1, max_gop=2)
    types = [r.frame_type for r in s.reports]
    assert types == [ids.FRAME_KEY, ids.FRAME_PREDICTED, ids.FRAME_KEY, ids.FRAME_PREDICTED]
    with pccodec.open(path) as r:
        seq = [(f.voxels.copy(), f.colours.copy()) for f in r]
    for order in ([3, 1, 2, 0], [1, 3]):
        with pccodec.open(path) as r:
            for i in order:
                f = r[i]
                assert np.array_equal(f.voxels, seq[i][0])
                assert np.array_equal(f.colours, seq[i][1])


def test_predicted_frames_are_lossless(small_walk, tmp_path):
    path = tmp_path / "p.spc"
    s = pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                       gop_threshold=1)
    assert [r.frame_type for r in s.reports][1:] == [ids.FRAME_PREDICTED] * 3
    with pccodec.open(path) as r:
        for f, p in zip(r, small_walk.ply_paths):
            src = read_ply(p)
            a, b = _sorted(src.positions, src.colours), _sorted(f.positions, f.colours)
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


@pytest.mark.parametrize("prune, missed_bound", [(0, 2.0), (4, 4.0)])
def test_tolerance_keeps_voxels_near_target(small_walk, tmp_path, prune, missed_bound):
    from scipy.spatial import cKDTree
    path = tmp_path / "t.spc"
    s = pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                       tolerance=2, prune=prune, gop_threshold=1, geometry_only=True)
    lossless = pccodec.encode(small_walk.ply_paths, tmp_path / "l.spc", gop_threshold=1,
                              skeleton=small_walk.skeleton_path, geometry_only=True)
    assert s.bytes < lossless.bytes
    with pccodec.open(path) as r:
        for f, p in zip(r, small_walk.ply_paths):
            src = read_ply(p).positions
            d, _ = cKDTree(src).query(f.positions)
            assert d.max() <= 2 + 1e-9                      # nothing invented beyond T
            d, _ = cKDTree(f.positions).query(src)
            assert d.max() <= missed_bound + 1e-9           # nothing missed beyond T (2T pruned)


def test_gop_decision_leaves_colour_out(tmp_path, rng):
    """Still geometry, fresh noise for colour in every frame: the prediction saves nearly all
    the geometry bits, while colour, coded intra either way, is most of each frame. With the
    threshold between the two ratios, a rule on total bytes would make every frame a key frame;
    this one keeps one GOP."""
    pos, _ = _blob(rng, n=6000)
    frames = [(pos, rng.integers(0, 256, size=pos.shape, dtype=np.uint8)) for _ in range(3)]
    s = pccodec.encode(frames, tmp_path / "g.spc", motion="none", gop_threshold=0.5)
    key, *pred = s.reports
    assert [r.frame_type for r in s.reports] == [ids.FRAME_KEY] + [ids.FRAME_PREDICTED] * 2
    for r in pred:
        assert r.total_bytes > 0.5 * key.total_bytes * r.points / key.points
        assert r.cost_ratio == pytest.approx((r.total_bytes - r.bytes["colour"]) / (
            (key.total_bytes - key.bytes["colour"]) * r.points / key.points))
        assert r.cost_ratio < 0.5


def test_tolerance_prunes_specks_only():
    from pccodec.geometry.tolerance import apply_tolerance
    plane = np.array([[x, y, 0] for x in range(12) for y in range(12)])
    pred = plane.copy()
    # The target: the plane lifted by one voxel (within T = 1), a missed slab two and three
    # voxels above it (a surface, not a speck), a speck two voxels above the plane (dropped)
    # and one far from it (kept: pruning moves nothing by more than 2T).
    slab = np.array([[x, y, z] for x in range(4) for y in range(4) for z in (2, 3)])
    near_speck, far_speck = (8, 8, 2), (20, 0, 1)
    target = np.concatenate([plane + [0, 0, 1], slab, [near_speck, far_speck]])
    out, _ = apply_tolerance(target, pred, 1.0, None, prune=4)
    got = {tuple(v) for v in out}
    assert {tuple(v) for v in pred} <= got                    # the prediction stays
    assert {tuple(v) for v in slab} <= got                    # a missed surface is coded
    assert near_speck not in got and far_speck in got
    out0, _ = apply_tolerance(target, pred, 1.0, None, prune=0)
    assert {near_speck, far_speck} <= {tuple(v) for v in out0}


def test_level_of_detail(tmp_path, rng):
    pos, col = _blob(rng, 5000)
    pccodec.encode([(pos, col)], tmp_path / "l.spc", intra_only=True)
    full = pccodec.open(tmp_path / "l.spc")[0]
    bits = full.seq.grid_bits
    for d in (0, 1, 3, bits - 1):
        f = pccodec.open(tmp_path / "l.spc", max_depth=d)[0]
        want = np.unique(full.voxels >> (bits - d), axis=0)
        assert f.level == d and f.colours is None
        assert np.array_equal(np.unique(f.voxels, axis=0), want)


def test_frame_names_and_fps(tmp_path, small_walk):
    pccodec.encode(small_walk.ply_paths[:2], tmp_path / "n.spc", fps=29.97, intra_only=True)
    with pccodec.open(tmp_path / "n.spc") as r:
        assert r.frame_name(1) == small_walk.ply_paths[1].name
        assert (r.header.fps_num, r.header.fps_den) == (2997, 100)


def test_bad_api_input(tmp_path, rng):
    with pytest.raises(InputError):
        pccodec.encode([], tmp_path / "x.spc")
    with pytest.raises(InputError):
        pccodec.encode([np.array([[np.nan, 0, 0]])], tmp_path / "x.spc")
    with pytest.raises(InputError):
        pccodec.encode([np.zeros((3, 2))], tmp_path / "x.spc")
    with pytest.raises(InputError):
        pccodec.encode([_blob(rng)], tmp_path / "x.spc", colour="lossy", colour_qp=0)
    with pytest.raises(InputError):
        pccodec.encode([_blob(rng)], tmp_path / "x.spc", motion="warp")
    with pytest.raises(InputError):
        pccodec.encode([np.zeros((1, 3))], tmp_path / "nodir" / "x.spc")
    with pytest.raises(InputError):
        pccodec.open(tmp_path / "missing.spc")


def test_corrupt_stream_is_typed(tmp_path, rng):
    pccodec.encode([_blob(rng)], tmp_path / "c.spc", intra_only=True)
    data = bytearray((tmp_path / "c.spc").read_bytes())
    data[len(data) // 2] ^= 0x40
    with pytest.raises(BitstreamError):
        with pccodec.open(bytes(data)) as r:
            list(r)


@pytest.mark.parametrize("reference", ["key", "previous"])
@pytest.mark.parametrize("max_gop, gop_threshold", [(2, 1.0), (32, 1.0), (32, 0.0)])
def test_encoder_threads_write_the_same_stream(small_walk, tmp_path, max_gop, gop_threshold,
                                               reference):
    # Motion searches run ahead against the key frame of their time (or the frame before);
    # when a frame turns into a key frame (max_gop, or a threshold that makes every frame a
    # key frame) those against a key frame are stale and searched again. The stream must not
    # change.
    out = []
    for threads in (1, 3):
        path = tmp_path / f"t{threads}.spc"
        s = pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                           gop_threshold=gop_threshold, max_gop=max_gop, threads=threads,
                           reference=reference)
        out.append((path.read_bytes(), [r.frame_type for r in s.reports]))
    assert out[0] == out[1]
    assert (ids.FRAME_KEY in out[0][1][1:]) == (max_gop == 2 or gop_threshold == 0.0)


def test_encoder_thread_count_is_checked(tmp_path):
    with pytest.raises(InputError):
        pccodec.encode([np.zeros((1, 3))], tmp_path / "x.spc", threads=0)

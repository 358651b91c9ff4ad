"""The fast-decoding profile (bitstream 1.8, TOOL_FAST_CODING, docs/fast-profile.md): its
kernels against their plain-Python references, level of detail, hostile payloads, and streams
through spc-encode --profile fast."""
import numpy as np
import pytest

import pccodec
from pccodec.attributes import fast_colour_common as fcc
from pccodec.attributes import fast_colour_reference as cref
from pccodec.attributes.fast_colour_decoder import (decode_coefficients_kernel,
                                                    decode_fast_colours, inverse_haar,
                                                    ycocg_to_rgb8_clamped)
from pccodec.attributes.fast_colour_encoder import (DEADZONE, _code, _drop_levels,
                                                    encode_fast_colours, forward_haar, qp_steps)
from pccodec.attributes.predictive_common import rgb_to_ycocg
from pccodec.bitstream import ids
from pccodec.entropy import rangecoder as rc
from pccodec.errors import BitstreamError, CorruptStreamError
from pccodec.geometry.fast_decoder import decode_fast_geometry
from pccodec.geometry.fast_encoder import encode_fast_geometry
from pccodec.geometry.fast_reference import decode_reference, encode_reference
from pccodec.morton import morton_codes
from pccodec.ply import read_ply


def _cloud(rng, depth, n):
    return np.unique(rng.integers(0, 1 << depth, (n, 3)), axis=0)


def _morton_sorted(v):
    return v[np.argsort(morton_codes(v), kind="stable")]


@pytest.mark.parametrize("seed", range(4))
def test_geometry_kernels_match_the_reference(seed):
    rng = np.random.default_rng(seed)
    depth = int(rng.integers(1, 6))
    v = _cloud(rng, depth, int(rng.integers(1, 250)))
    pred = None
    if seed % 2:
        pred = np.unique(np.clip(v + rng.integers(-1, 2, v.shape), 0, (1 << depth) - 1), axis=0)
    payload, order = encode_fast_geometry(v, depth, pred)
    assert payload == encode_reference(v, depth, pred)
    dec = decode_fast_geometry(payload, depth, len(v), pred)
    assert np.array_equal(dec, v[order]) and np.array_equal(dec, _morton_sorted(v))
    assert [tuple(r) for r in dec.tolist()] == decode_reference(payload, depth, pred)


def test_prediction_is_used_and_must_match():
    rng = np.random.default_rng(7)
    v = _cloud(rng, 6, 3000)
    intra, _ = encode_fast_geometry(v, 6)
    pred, _ = encode_fast_geometry(v, 6, v)
    assert len(pred) < len(intra) / 3            # a perfect prediction leaves little to code
    try:                                         # without the prediction: wrong, or caught
        got = decode_fast_geometry(pred, 6, len(v), None)
    except CorruptStreamError:
        got = None
    assert got is None or not np.array_equal(got, _morton_sorted(v))


def test_level_of_detail_reads_only_its_levels():
    rng = np.random.default_rng(3)
    v = _cloud(rng, 7, 4000)
    payload, _ = encode_fast_geometry(v, 7)
    sizes = np.frombuffer(payload[:28], dtype="<u4")
    keep = 28 + int(sizes[:4].sum())
    junk = payload[:keep] + bytes(255 - b for b in payload[keep:])   # levels 4..6 garbled
    coarse = np.unique(v >> 3, axis=0)
    for p in (payload, junk):
        assert np.array_equal(decode_fast_geometry(p, 7, len(v), max_depth=4),
                              _morton_sorted(coarse))
    with pytest.raises(CorruptStreamError):
        decode_fast_geometry(junk, 7, len(v))


@pytest.mark.parametrize("seed", range(3))
def test_colour_kernels_match_the_reference(seed):
    rng = np.random.default_rng(10 + seed)
    n = int(rng.integers(2, 300))
    vals = rng.integers(-300, 300, (n, 3))
    k = fcc.n_levels(n)
    m, off = fcc.level_layout(n)
    qp = (0, 30, 42)[seed]
    sy, sc = qp_steps(qp, k, False), qp_steps(qp, k, True)
    q, dc = forward_haar(vals, m, off, sy, sc, DEADZONE)
    rq, rdc = cref.forward(vals.tolist(), sy.tolist(), sc.tolist(), DEADZONE)
    assert dc.tolist() == rdc and sum(rq, []) == q.tolist()
    ty, tc = _drop_levels(q, off, sy, sc, qp == 0)
    rq = [q[off[i]:off[i + 1]].tolist() for i in range(k)]
    body = _code(q, m, off, ty, tc)
    assert body == cref.encode_coefficients(rq, ty.tolist(), tc.tolist())
    got, over, ok = decode_coefficients_kernel(np.frombuffer(body, np.uint8), 0, m, off, ty, tc,
                                               rc.new_model(fcc.N_COLOUR_CONTEXTS))
    assert ok and over <= 8 and np.array_equal(got, q)
    assert sum(cref.decode_coefficients(body, n, ty.tolist(), tc.tolist()), []) == q.tolist()
    out, ok = inverse_haar(q, dc, m, off, ty, tc)
    assert ok and out.tolist() == cref.inverse(rq, dc.tolist(), ty.tolist(), tc.tolist())
    if qp == 0:
        assert np.array_equal(out, vals)            # every step 1: lossless
    rgb = rng.integers(0, 256, (n, 3)).astype(np.uint8)
    assert np.array_equal(ycocg_to_rgb8_clamped(rgb_to_ycocg(rgb).astype(np.int64)), rgb)


def test_colour_lossless_and_lossy_with_reference():
    rng = np.random.default_rng(5)
    g = np.arange(16)
    v = _morton_sorted(np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3))
    base = (v * 12).astype(np.uint8)                    # smooth colours on a dense block
    col = np.clip(base.astype(int) + rng.integers(-3, 4, base.shape), 0, 255).astype(np.uint8)
    assert np.array_equal(decode_fast_colours(v, encode_fast_colours(v, col, 7), 7), col)
    lossy = encode_fast_colours(v, col, 7, qp=34)
    dec = decode_fast_colours(v, lossy, 7)
    assert len(lossy) < len(encode_fast_colours(v, col, 7)) / 3
    assert np.abs(dec.astype(int) - col).mean() < 8
    with_ref = encode_fast_colours(v, col, 7, qp=34, reference=base)
    assert with_ref[0] == fcc.REF_CARRIED and len(with_ref) < len(lossy)
    assert np.abs(decode_fast_colours(v, with_ref, 7, reference=base).astype(int)
                  - col).mean() < 8


def test_hostile_payloads_raise_one_typed_error():
    rng = np.random.default_rng(9)
    v = _morton_sorted(_cloud(rng, 6, 1500))
    geom, _ = encode_fast_geometry(v, 6)
    col = encode_fast_colours(v, rng.integers(0, 256, v.shape).astype(np.uint8), 6, qp=30)
    for _ in range(60):
        for payload, decode in ((geom, lambda p: decode_fast_geometry(p, 6, len(v))),
                                (col, lambda p: decode_fast_colours(v, p, 6))):
            b = bytearray(payload)
            if rng.random() < 0.5:
                b = b[:int(rng.integers(0, len(b)))]
            else:
                for _ in range(3):
                    b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
            try:
                decode(bytes(b))
            except BitstreamError:
                pass


@pytest.fixture(scope="module")
def fast_stream(small_walk, tmp_path_factory):
    path = tmp_path_factory.mktemp("fast") / "f.spc"
    s = pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                       gop_threshold=1, profile="fast")
    return path, s


def test_profile_fast_streams_decode_losslessly(small_walk, fast_stream):
    path, s = fast_stream
    assert [r.frame_type for r in s.reports] == [ids.FRAME_KEY] + [ids.FRAME_PREDICTED] * 3
    with pccodec.open(path, threads=2) as r:
        assert r.version == (1, ids.MINOR_FAST_CODING)
        assert r.header.tools & ids.TOOL_FAST_CODING
        assert not r.header.tools & ids.TOOL_CONTEXT_CARRY
        for f, p in zip(r, small_walk.ply_paths):
            src = read_ply(p)
            order = np.lexsort(src.positions.T[::-1])
            mine = np.lexsort(f.positions.T[::-1])
            assert np.array_equal(f.positions[mine], np.unique(src.positions, axis=0))
            assert np.array_equal(f.colours[mine], src.colours[order])


def test_default_profile_is_unchanged(small_walk, tmp_path):
    s = pccodec.encode(small_walk.ply_paths[:1], tmp_path / "d.spc", intra_only=True)
    with pccodec.open(s.path) as r:
        assert not r.header.tools & ids.TOOL_FAST_CODING and r.version[1] < 7


def test_context_carry_is_not_a_fast_tool(fast_stream, tmp_path):
    from pccodec.errors import InputError
    with pccodec.open(fast_stream[0]) as r:
        assert r.metadata["settings"]["profile"] == "fast"
        assert r.metadata["settings"]["context_carry"] is False
    with pytest.raises(InputError, match="context-carry"):
        pccodec.encode([np.zeros((1, 3))], tmp_path / "x.spc", profile="fast", context_carry=True)

"""Lossy colour coding (fixed-point RAHT): kernels bit-exact against the reference, and the
rate/quality behaviour that the qp promises."""
import numpy as np
import pytest

from pccodec.attributes import colour_common as cc
from pccodec.attributes import colour_syntax as cs
from pccodec.attributes import raht_mixing as mixing
from pccodec.attributes import raht_common as raht
from pccodec.attributes import reference as ref
from pccodec.attributes.colour_decoder import decode_colours, decode_raht_kernel
from pccodec.attributes.colour_encoder import RDO_LAMBDA, _encode_raht, encode_colours
from pccodec.entropy import rangecoder as rc
from pccodec.metrics.colour import rgb_to_ycbcr_bt709

from colour_helpers import shell_cloud


def _y_psnr(a, b):
    mse = np.mean((rgb_to_ycbcr_bt709(a)[:, 0] - rgb_to_ycbcr_bt709(b)[:, 0]) ** 2)
    return np.inf if mse == 0 else 10 * np.log10(255 ** 2 / mse)


def test_qp_step_doubles_every_six():
    assert raht.qp_step(4) == 64
    for qp in range(1, cs.MAX_QP - 6):
        assert raht.qp_step(qp + 6) == 2 * raht.qp_step(qp)
        assert raht.qp_step(qp + 1) > raht.qp_step(qp)


def test_fixed_point_colour_matrices_roundtrip_closely():
    rgb = np.random.default_rng(0).integers(0, 256, size=(5000, 3)).astype(np.uint8)
    back = raht.yuv_fixed_to_rgb(raht.rgb_to_yuv_fixed(rgb))
    assert np.abs(back.astype(int) - rgb).max() <= 1


@pytest.mark.parametrize("seed", range(3))
def test_raht_kernels_match_reference(seed):
    depth = 5
    vox, col = shell_cloud(seed, 200, depth=depth, noise=10.0)
    order, codes = cc.decode_order(vox, depth)
    values = raht.rgb_to_yuv_fixed(cc.in_decode_order(col, order))
    pairs, level_start = raht.raht_pairs(codes, depth)
    ref_pairs = ref.raht_pairs(codes.tolist(), depth)
    levels = np.repeat(np.arange(3 * depth), np.diff(level_start))
    assert [(int(b), *map(int, p)) for b, p in zip(levels, pairs)] == ref_pairs
    h, dc = raht.raht_forward(values, pairs)
    rh, rdc = ref.raht_forward(values.tolist(), ref_pairs)
    assert h.tolist() == rh and dc.tolist() == rdc
    # method 1 (no skipped levels, no previous-pair contexts), method 2, then method 3
    m1, m2, m3 = cs.METHOD_RAHT, cs.METHOD_RAHT_LOD, cs.METHOD_RAHT_MIX
    for qp, qpc, skip, method in ((10, 16, (0, 0, 0), m1), (28, 34, (0, 0, 0), m1),
                                  (10, 16, (0, 0, 0), m2), (28, 34, (2, 5, 5), m2),
                                  (40, 40, (7, 3, 3), m2), (10, 16, (0, 0, 0), m3),
                                  (28, 34, (0, 0, 0), m3), (34, 40, (2, 5, 5), m3)):
        sy, sc = raht.qp_step(qp), raht.qp_step(qpc)
        body, mean = _encode_raht(values, codes, pairs, level_start, sy, sc, np.array(skip),
                                  method)
        assert body == ref.encode_raht(values.tolist(), codes.tolist(), depth, sy, sc,
                                       RDO_LAMBDA, skip, method)
        out, overrun, ok = decode_raht_kernel(np.frombuffer(body, np.uint8), 0, codes, pairs,
                                              level_start, sy, sc, np.array(skip), method != m1,
                                              method == m3, rc.new_model(mixing.N_MODEL_RAHT_MIX),
                                              mixing.raht_mixer(), np.zeros((0, 3), np.int64))
        assert ok and overrun <= 8
        assert out.tolist() == ref.decode_raht(body, codes.tolist(), depth, sy, sc, skip, method)
        assert mean.tolist() == out.tolist()      # the encoder knows the decoder's values
        if method != m1 and skip == (0, 0, 0) and qp == 28:   # their contexts are in use
            assert body != _encode_raht(values, codes, pairs, level_start, sy, sc,
                                        np.array(skip), method - 1)[0]


def test_quality_and_size_are_monotone_in_qp():
    vox, col = shell_cloud(3, 2000, depth=7, noise=8.0)
    sizes, psnrs = [], []
    for qp in (4, 16, 28, 40, 52):
        payload = encode_colours(vox, col, 7, qp=qp)
        sizes.append(len(payload))
        psnrs.append(_y_psnr(col, decode_colours(vox, payload, 7)))
    assert all(a > b for a, b in zip(sizes, sizes[1:])), sizes
    assert all(a > b for a, b in zip(psnrs, psnrs[1:])), psnrs
    assert psnrs[0] > 40


def test_lossy_reference_mode_helps_when_the_reference_is_close():
    vox, col = shell_cloud(4, 1500, depth=7, noise=30.0)
    rng = np.random.default_rng(4)
    near = np.clip(col.astype(int) + rng.integers(-1, 2, size=col.shape), 0, 255).astype(np.uint8)
    intra = encode_colours(vox, col, 7, qp=22)
    # ref_mode 3 (inter RAHT, v1.7) by default, ref_mode 1 for older streams
    for inter_raht, mode in ((True, cs.REF_INTER), (False, cs.REF_DIRECT)):
        inter = encode_colours(vox, col, 7, qp=22, reference=near, inter_raht=inter_raht)
        assert cs.read_header(inter, len(vox))[3] == mode
        assert len(inter) < len(intra)
        assert _y_psnr(col, decode_colours(vox, inter, 7, reference=near)) > 38


def _psnrs(a, b):
    err = rgb_to_ycbcr_bt709(a) - rgb_to_ycbcr_bt709(b)
    return 10 * np.log10(255 ** 2 / np.mean(err ** 2, axis=0))


def test_chroma_offset_trades_chroma_bits():
    vox, col = shell_cloud(5, 1500, depth=7, noise=8.0)
    plain = encode_colours(vox, col, 7, qp=28)
    coarse = encode_colours(vox, col, 7, qp=28, chroma_qp_offset=12)
    assert cs.read_header(coarse, len(vox))[2] == 40
    assert cs.read_header(plain, len(vox))[2] == 34          # the default offset at qp 28: 6
    assert cs.read_header(encode_colours(vox, col, 7, qp=46), len(vox))[2] == 58   # 12 at 40+
    assert len(coarse) < len(plain)
    p_plain = _psnrs(col, decode_colours(vox, plain, 7))
    p_coarse = _psnrs(col, decode_colours(vox, coarse, 7))
    assert (p_coarse[1:] < p_plain[1:] - 1).all()
    # luma is coded alike; only RGB clipping of the coarser chroma moves its PSNR a little
    assert abs(p_coarse[0] - p_plain[0]) < 1.0


def test_method_1_payloads_still_decode():
    # v1.0 streams carry method 1 (no level fields): the same body without skipped levels
    vox, col = shell_cloud(6, 1200, depth=7, noise=8.0)
    order, codes = cc.decode_order(vox, 7)
    values = raht.rgb_to_yuv_fixed(cc.in_decode_order(col, order))
    pairs, level_start = raht.raht_pairs(codes, 7)
    body, mean = _encode_raht(values, codes, pairs, level_start, raht.qp_step(30), raht.qp_step(36),
                              cs.skip_array(0, 0), cs.METHOD_RAHT)
    payload = cs.write_header(cs.METHOD_RAHT, 30, 36, cs.REF_NONE, len(vox)) + body
    out = decode_colours(vox, payload, 7)
    assert np.array_equal(out, cc.from_decode_order(raht.yuv_fixed_to_rgb(mean), order))


def test_encoder_skips_fine_levels_at_low_rates():
    vox, col = shell_cloud(7, 4000, depth=8, noise=6.0)
    payload = encode_colours(vox, col, 8, qp=46)
    assert payload[1] == cs.METHOD_RAHT_MIX
    skip_y, skip_c = cs.read_skip_levels(payload, payload[1], 8)
    assert skip_y > 0 and skip_c >= skip_y
    # the search's choice against coding every level: fewer bytes, hardly any luma lost
    order, codes = cc.decode_order(vox, 8)
    values = raht.rgb_to_yuv_fixed(cc.in_decode_order(col, order))
    pairs, level_start = raht.raht_pairs(codes, 8)
    full, mean = _encode_raht(values, codes, pairs, level_start, raht.qp_step(46),
                              raht.qp_step(payload[3]), cs.skip_array(0, 0))
    full_rgb = cc.from_decode_order(raht.yuv_fixed_to_rgb(mean), order)
    assert len(payload) < cs.body_start(cs.METHOD_RAHT_MIX) + len(full)
    assert _y_psnr(col, decode_colours(vox, payload, 8)) > _y_psnr(col, full_rgb) - 0.5


def test_screened_lossy_modes_and_the_skip_hint(monkeypatch):
    """Above the screening size the lossy modes are screened at the skip search's first point:
    same payload as coding both in full. Starting the skip search at its own answer (what the
    sequence encoder passes on from the previous frame) keeps that answer."""
    from pccodec.attributes import colour_encoder as ce
    vox, col = shell_cloud(12, 9000, depth=8, noise=30.0)
    assert len(vox) >= ce.SCREEN_MIN_POINTS
    rng = np.random.default_rng(12)
    for ref in (np.clip(col.astype(int) + rng.integers(-1, 2, size=col.shape), 0, 255),
                rng.integers(0, 256, size=col.shape)):
        ref = ref.astype(np.uint8)
        screened = encode_colours(vox, col, 8, qp=22, reference=ref)
        with monkeypatch.context() as m:
            m.setattr(ce, "SCREEN_MIN_POINTS", 10 ** 9)
            assert screened == encode_colours(vox, col, 8, qp=22, reference=ref)
    for qp in (16, 34):
        plain = encode_colours(vox, col, 8, qp=qp)
        skips = cs.read_skip_levels(plain, plain[1], 8)
        assert encode_colours(vox, col, 8, qp=qp, skip_hint=skips) == plain
        decoded = decode_colours(vox, encode_colours(vox, col, 8, qp=qp, skip_hint=(20, 24)), 8)
        assert _y_psnr(col, decoded) > 20                    # any start gives a valid payload
        # without the search the hint is used as it is, in one trial coding
        coded = []
        with monkeypatch.context() as m:
            m.setattr(ce, "_encode_raht", lambda *a, **k: coded.append(a[5]) or
                      _encode_raht(*a, **k))
            fixed = encode_colours(vox, col, 8, qp=qp, skip_hint=(3, 5), skip_search=False)
        assert cs.read_skip_levels(fixed, fixed[1], 8) == (3, 5) and len(coded) == 1
        assert _y_psnr(col, decode_colours(vox, fixed, 8)) > 20


def test_sequence_searches_skipped_levels_every_interval(small_walk, tmp_path, monkeypatch):
    """The sequence encoder searches the skipped levels every SKIP_SEARCH_INTERVAL frames; the
    frames between reuse the last frame's, which their payloads then carry."""
    import pccodec
    from pccodec import sequence_encoder as se
    calls = []
    real = se.encode_colours

    def spy(*a, **k):
        payload = real(*a, **k)
        calls.append((k["skip_search"], k["skip_hint"], cs.read_skip_levels(payload, payload[1],
                                                                           a[2])))
        return payload
    monkeypatch.setattr(se, "encode_colours", spy)
    monkeypatch.setattr(se, "SKIP_SEARCH_INTERVAL", 2)
    path = tmp_path / "l.spc"
    pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                   colour="lossy", colour_qp=40, gop_threshold=1)
    assert [c[0] for c in calls] == [True, False, True, False]
    assert calls[0][1] is None
    for prev, cur in zip(calls, calls[1:]):
        assert cur[1] == prev[2]                    # each frame starts from the last choice
    assert calls[1][2] == calls[0][2] and calls[3][2] == calls[2][2]
    with pccodec.open(path) as r:
        assert all(len(f.colours) == len(f.voxels) for f in r)

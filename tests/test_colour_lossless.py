"""Lossless colour coding: exact round trips, and the kernels bit-exact against the reference."""
import math

import numpy as np
import pytest

from pccodec.attributes import colour_common as cc
from pccodec.attributes import colour_syntax as cs
from pccodec.attributes import neighbour_search as ns
from pccodec.attributes import predictive_common as pc
from pccodec.attributes import raht_common as raht
from pccodec.attributes import reference as ref
from pccodec.attributes.colour_decoder import decode_colours
from pccodec.attributes.colour_encoder import (encode_colours, encode_predictive_kernel,
                                               merge_duplicate_colours)
from pccodec.attributes.colour_decoder import decode_predictive_kernel, ycocg_to_rgb8
from pccodec.datasets import loot_frame
from pccodec.morton import morton_codes
from pccodec.entropy import rangecoder as rc
from pccodec.errors import InputError
from pccodec.ply import read_ply

from colour_helpers import shell_cloud


def test_ycocg_r_is_exactly_reversible():
    rgb = np.array([(r, g, b) for r in range(0, 256, 5) for g in range(0, 256, 3)
                    for b in (0, 1, 127, 128, 254, 255)], dtype=np.uint8)
    ycc = pc.rgb_to_ycocg(rgb)
    assert ycc[:, 0].min() >= 0 and ycc[:, 0].max() <= 255
    assert np.abs(ycc[:, 1:]).max() <= 255
    back, ok = ycocg_to_rgb8(ycc)
    assert ok and np.array_equal(back, rgb)
    assert [list(ref.ycocg_to_rgb(*map(int, row))) for row in ycc[::97]] == rgb[::97].tolist()
    _, ok = ycocg_to_rgb8(np.array([[0, 0, 0], [255, 255, 0]], dtype=np.int32))
    assert not ok                                  # a value outside 0..255 is reported


def test_isqrt_is_exact():
    rng = np.random.default_rng(0)
    xs = [0, 1, 2, 3, 4, (1 << 62) - 1, (1 << 52) + 1] + rng.integers(0, 1 << 62, 300).tolist()
    for x in xs:
        r = int(raht.isqrt(np.int64(x)))
        assert r == math.isqrt(x), x


@pytest.mark.parametrize("seed", range(4))
def test_morton_and_neighbours_match_reference(seed):
    vox, _ = shell_cloud(seed, 300, depth=5 + seed % 2)
    depth = 5 + seed % 2
    codes = morton_codes(vox)
    assert codes.tolist() == [ref.morton_code(*map(int, p), depth) for p in vox]
    order, sorted_codes = cc.decode_order(vox, depth)
    coords = cc.in_decode_order(vox, order)
    nb, nd = ns.find_neighbours(coords, sorted_codes, depth)
    expect = ref.neighbours([tuple(map(int, p)) for p in coords])
    assert sum(len(e) for e in expect) > len(expect)     # the cloud really has neighbours
    for i, e in enumerate(expect):
        got = [(int(q), int(d)) for q, d in zip(nb[i], nd[i]) if q >= 0]
        assert got == e


@pytest.mark.parametrize("seed,mode", [(0, cs.REF_NONE), (1, cs.REF_NONE), (2, cs.REF_DIRECT),
                                       (3, cs.REF_DPCM)])
def test_predictive_kernels_match_reference(seed, mode):
    vox, col = shell_cloud(seed, 250)
    order, codes = cc.decode_order(vox, 5)
    nb, nd = ns.find_neighbours(cc.in_decode_order(vox, order), codes, 5)
    sig = pc.rgb_to_ycocg(cc.in_decode_order(col, order))
    if mode != cs.REF_NONE:
        sig = sig - pc.rgb_to_ycocg(np.roll(cc.in_decode_order(col, order), 1, axis=0))
    default = np.array([128, 0, 0] if mode == cs.REF_NONE else [0, 0, 0], dtype=np.int64)
    use_nb = mode != cs.REF_DIRECT
    buf = np.zeros(sig.shape[0] * 12 + 64, dtype=np.uint8)
    need = encode_predictive_kernel(np.ascontiguousarray(sig), nb, nd, use_nb, default,
                                    rc.new_model(pc.N_MODEL_DPCM), rc.new_encoder_state(), buf)
    nbrs = [[(int(q), int(d)) for q, d in zip(nb[i], nd[i]) if q >= 0] for i in range(len(nb))]
    expect = ref.encode_predictive(sig.tolist(), nbrs, use_nb, default.tolist())
    assert bytes(buf[:need]) == expect
    assert ref.decode_predictive(expect, nbrs, use_nb, default.tolist()) == sig.tolist()
    out, overrun, ok = decode_predictive_kernel(np.frombuffer(expect, np.uint8), 0, nb, nd,
                                                use_nb, default, rc.new_model(pc.N_MODEL_DPCM))
    assert ok and overrun <= 8 and np.array_equal(out, sig)


@pytest.mark.parametrize("seed", range(3))
def test_lossless_roundtrip_any_order(seed):
    vox, col = shell_cloud(seed, 500, depth=6, noise=20.0)
    payload = encode_colours(vox, col, 6)
    assert np.array_equal(decode_colours(vox, payload, 6), col)


def test_lossless_extreme_colours_and_tiny_clouds():
    rng = np.random.default_rng(5)
    for n in (0, 1, 2, 7):
        vox = np.unique(rng.integers(0, 8, size=(n, 3)), axis=0) if n else np.zeros((0, 3), int)
        col = rng.choice(np.array([0, 1, 254, 255], np.uint8), size=(vox.shape[0], 3))
        assert np.array_equal(decode_colours(vox, encode_colours(vox, col, 3), 3), col)


def test_reference_colours_shrink_the_payload_and_roundtrip():
    vox, col = shell_cloud(7, 500, depth=6, noise=25.0)
    rng = np.random.default_rng(7)
    near = np.clip(col.astype(int) + rng.integers(-2, 3, size=col.shape), 0, 255).astype(np.uint8)
    intra = encode_colours(vox, col, 6)
    inter = encode_colours(vox, col, 6, reference=near)
    assert cs.read_header(inter, len(vox))[3] != cs.REF_NONE and len(inter) < len(intra)
    assert np.array_equal(decode_colours(vox, inter, 6, reference=near), col)
    # a useless reference: the encoder falls back to intra coding
    junk = rng.integers(0, 256, size=col.shape).astype(np.uint8)
    fallback = encode_colours(vox, col, 6, reference=junk)
    assert cs.read_header(fallback, len(vox))[3] == cs.REF_NONE
    assert np.array_equal(decode_colours(vox, fallback, 6, reference=junk), col)


def test_merge_duplicates_takes_the_rounded_mean():
    vox = np.array([[1, 2, 3], [0, 0, 0], [1, 2, 3], [1, 2, 3]])
    col = np.array([[10, 0, 255], [5, 5, 5], [11, 1, 255], [11, 2, 254]], dtype=np.uint8)
    uv, uc = merge_duplicate_colours(vox, col)
    assert uv.tolist() == [[0, 0, 0], [1, 2, 3]]
    assert uc.tolist() == [[5, 5, 5], [11, 1, 255]]


def test_bad_input_raises_input_error():
    vox, col = shell_cloud(0, 50)
    with pytest.raises(InputError):
        encode_colours(np.vstack([vox, vox[:1]]), np.vstack([col, col[:1]]), 5)
    with pytest.raises(InputError):
        encode_colours(vox, col[:-1], 5)
    with pytest.raises(InputError):
        encode_colours(vox, col, 5, qp=99)
    with pytest.raises(InputError):
        encode_colours(vox + 40, col, 5)


def test_loot_frame_lossless_exact_and_below_tmc13():
    path = loot_frame(1)
    if path is None:
        pytest.skip("shared loot frames not available")
    cloud = read_ply(path)
    vox = np.rint(cloud.positions).astype(np.int64)
    payload = encode_colours(vox, cloud.colours, 10)
    assert np.array_equal(decode_colours(vox, payload, 10), cloud.colours)
    # TMC13 v23 lossless RAHT spends 8.63 colour bits per point on this frame (anchors)
    assert len(payload) * 8 / vox.shape[0] < 8.63


@pytest.mark.parametrize("reference", ["near", "junk"])
def test_screened_modes_pick_what_coding_every_mode_picks(monkeypatch, reference):
    """Clouds big enough for the mode screen (a prefix of the points): the payload is the one
    coding all three modes in full gives, whichever mode wins."""
    from pccodec.attributes import colour_encoder as ce
    vox, _ = shell_cloud(11, 70000, depth=9)
    assert len(vox) // ce.SCREEN_FRACTION >= ce.SCREEN_MIN_POINTS
    rng = np.random.default_rng(11)
    smooth = 128 + 60 * np.sin(vox[:, [0, 1, 2]] / np.array([40.0, 55.0, 70.0]))
    col = np.clip(smooth + rng.normal(0, 25, size=vox.shape), 0, 255).astype(np.uint8)
    ref = (np.clip(col.astype(int) + rng.integers(-2, 3, size=col.shape), 0, 255)
           if reference == "near" else rng.integers(0, 256, size=col.shape)).astype(np.uint8)
    calls = []
    real = ce._encode_predictive
    monkeypatch.setattr(ce, "_encode_predictive",
                        lambda sig, *a: calls.append(len(sig)) or real(sig, *a))
    screened = encode_colours(vox, col, 9, reference=ref)
    assert sum(n == len(vox) for n in calls) == 1           # one mode coded in full
    monkeypatch.setattr(ce, "SCREEN_MIN_POINTS", 10 ** 9)
    assert screened == encode_colours(vox, col, 9, reference=ref)
    assert (cs.read_header(screened, len(vox))[3] == cs.REF_NONE) == (reference == "junk")

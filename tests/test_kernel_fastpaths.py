"""The speed paths of the entropy and geometry kernels give the same results as the plain forms
they replace: a range coder run with its state in registers, the decoder's speculative
contexts, the PEXT cube extraction, and the 16-bit storage of model and APM rows."""
import numpy as np
import pytest
from numba import njit

from pccodec.entropy import rangecoder as rc
from pccodec.entropy.mixer import apm_update, new_apm
from pccodec.entropy.model_common import COUNT_MAX, PROB_HALF, PROB_MAX, PROB_MIN
from pccodec.entropy.reference import RefDecoder
from pccodec.geometry import octree_common as oc
from pccodec.intrinsics import HAS_FAST_PEXT, _pext_loop, pext64


@njit(cache=True)
def _encode_bit_by_bit(st, probs, bits, buf):
    for t in range(bits.shape[0]):
        rc.enc_bit_p(st, buf, np.int64(probs[t]), np.int64(bits[t]))
    return rc.enc_finish(st, buf)


def _random_run(seed, n):
    rng = np.random.default_rng(seed)
    probs = rng.integers(PROB_MIN, PROB_MAX + 1, n).astype(np.uint16)
    # bits that mostly follow their probability, with stretches that do not
    bits = (rng.integers(0, 65536, n) < probs).astype(np.uint8)
    bits[rng.random(n) < 0.05] ^= 1
    return probs, bits


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_enc_run_writes_the_bytes_of_bit_by_bit_coding(seed):
    probs, bits = _random_run(seed, 20000)
    a = np.zeros(8192, np.uint8)
    na = _encode_bit_by_bit(rc.new_encoder_state(), probs, bits, a)
    b = np.zeros(8192, np.uint8)
    st = rc.new_encoder_state()
    rc.enc_run(st, b, probs, bits, bits.shape[0])
    nb = rc.enc_finish(st, b)
    assert na == nb and np.array_equal(a[:na], b[:nb])
    small = np.zeros(16, np.uint8)                   # too small: the needed size is reported
    st = rc.new_encoder_state()
    rc.enc_run(st, small, probs, bits, bits.shape[0])
    assert rc.enc_finish(st, small) == na


@njit(cache=True)
def _decode_local(data, probs, end):
    st = rc.dec_init(data, 0, end)
    n = probs.shape[0]
    a = np.empty(n, np.int64)
    code, rng, pos, e, over = rc.dec_state_load(st)
    for t in range(n):
        a[t], code, rng, pos, over = rc.dec_bit_local(data, code, rng, pos, e, over,
                                                      np.int64(probs[t]))
    rc.dec_state_store(st, code, rng, pos, over)
    return a, st


@pytest.mark.parametrize("cut", [0, 7, 200])
def test_local_state_decoder_matches_the_reference_decoder(cut):
    probs, bits = _random_run(4, 5000)
    buf = np.zeros(4096, np.uint8)
    st = rc.new_encoder_state()
    rc.enc_run(st, buf, probs, bits, bits.shape[0])
    size = rc.enc_finish(st, buf)
    a, s1 = _decode_local(buf[:size], probs, size - cut)
    ref = RefDecoder(buf[:size - cut].tobytes())
    assert a.tolist() == [ref.bit_p(int(p)) for p in probs]
    assert (s1[rc.D_POS], s1[rc.D_OVER]) == (ref.pos, ref.overrun)
    if cut == 0:
        assert np.array_equal(a, bits)
    else:
        assert s1[rc.D_OVER] > 0                     # reading past the end is counted


@njit(cache=True)
def _update_runs(model_a, model_b, apm_a, apm_b, ctxs, bits):
    for t in range(bits.shape[0]):
        rc.model_update(model_a, ctxs[t], bits[t])
        rc.model_update(model_b, ctxs[t], bits[t])
        knot = ctxs[t] % 33
        apm_update(apm_a, ctxs[t], knot, bits[t])
        apm_update(apm_b, ctxs[t], knot, bits[t])


def test_sixteen_bit_rows_hold_every_state_exactly():
    """Long runs of one bit drive probabilities to their extremes: uint16 rows must track an
    int64 copy exactly (no wrap-around at 0 or 65536)."""
    rng = np.random.default_rng(5)
    n_ctx = 8
    runs = [np.full(rng.integers(1, 3000), rng.integers(0, 2)) for _ in range(60)]
    mixed = np.concatenate(runs)
    # context 0 sees only zeros, 1 only ones (to the extremes), 2..7 runs of both
    bits = np.concatenate([np.zeros(3000), np.ones(3000), mixed]).astype(np.int64)
    ctxs = np.concatenate([np.zeros(3000), np.ones(3000),
                           2 + rng.integers(0, 6, mixed.shape[0])]).astype(np.int64)
    m16 = rc.new_model(n_ctx)
    m64 = m16.astype(np.int64)
    a16 = new_apm(n_ctx)
    a64 = a16.astype(np.int64)
    _update_runs(m16, m64, a16, a64, ctxs, bits)
    assert np.array_equal(m16, m64) and np.array_equal(a16, a64)
    assert m64[0, 0] == m64[0, 1] == 0 and m64[1, 0] >= 65521 and m64[1, 1] >= 65409
    assert np.all(m64[:2, 2] == COUNT_MAX)
    assert a64[0].min() == 0 and a64[1].max() > 65400
    fresh = rc.new_model(3)
    assert fresh.dtype == np.uint16 and np.all(fresh[:, 0] == PROB_HALF)
    assert np.all(fresh[:, 1] == PROB_HALF) and np.all(fresh[:, 2:] == 0)


@njit(cache=True)
def _pext_jit(x, mask):
    return pext64(x, mask)


def test_cube_extraction_paths_agree():
    rng = np.random.default_rng(6)
    masks = rng.integers(0, 2 ** 63, 3000, dtype=np.int64).astype(np.uint64) * np.uint64(2) \
        + rng.integers(0, 2, 3000).astype(np.uint64)
    sel = np.uint64(oc.CUBE_CELLS)
    for m in masks[:300]:
        for child in range(8):
            rows = oc._cube_rows(m, child)
            shifted = m >> np.uint64((child >> 2) * 16 + ((child >> 1) & 1) * 4 + (child & 1))
            assert _pext_loop(shifted, sel) == rows
            assert oc._cube27(m, child) == rows
            if HAS_FAST_PEXT:
                assert _pext_jit(shifted, sel) == rows


def _random_level(seed, n=400, depth=6):
    rng = np.random.default_rng(seed)
    v = np.unique(rng.integers(0, 1 << depth, (n, 3)), axis=0)
    v = v[oc.morton_order(v, depth)]
    levels = oc.build_levels(v, depth)
    nx = ny = nz = np.zeros(1, np.int64)
    nbr = oc.ROOT_NEIGHBOURS
    for level in range(depth - 1):
        nx, ny, nz, nbr = oc.expand_level(nx, ny, nz, nbr, levels[level][3])
    return nbr, levels[depth - 1][3]


@pytest.mark.parametrize("seed", [7, 8])
def test_speculative_windows_and_contexts_match_direct_ones(seed):
    nbr, occ = _random_level(seed)
    ctx = np.zeros(oc.N_INPUTS_PRED, np.int64)
    c0 = np.zeros_like(ctx)
    c1 = np.zeros_like(ctx)
    pm = np.uint64(0x0123456789ABCDEF)
    for j in range(1, occ.shape[0]):
        k1, u, n27 = map(np.uint64, oc.node_window(nbr, occ, j))   # numba returns plain ints
        ks, us, ns, op = oc.node_window_split(nbr, occ, j, j - 1)
        full = np.uint64(ks) | (oc.CONTRIB[op, occ[j - 1]] if op >= 0 else np.uint64(0))
        assert (full, us, ns) == (k1, u, n27)
        o8 = 0
        for i in range(1, 8):                      # child i given sibling i - 1 both ways
            prev = i - 1
            ku = u & ~oc.OWN[prev]
            for use_pred in (False, True):
                n = oc.N_INPUTS_PRED if use_pred else oc.N_INPUTS_INTRA
                s0, s1 = oc.sibling_contexts(k1, ku, n27, o8, pm, i, 2, use_pred, c0, c1)
                assert s0 == oc.child_contexts(k1, ku, n27, o8, pm, i, 2, use_pred, ctx)
                assert np.array_equal(c0[:n], ctx[:n])
                assert s1 == oc.child_contexts(k1 | oc.OWN[prev], ku, n27, o8 | (1 << prev),
                                               pm, i, 2, use_pred, ctx)
                assert np.array_equal(c1[:n], ctx[:n])
            if (occ[j] >> prev) & 1:
                o8 |= 1 << prev
                k1 |= oc.OWN[prev]
            u = ku


def test_pext_is_not_used_when_numba_targets_a_generic_cpu():
    """With NUMBA_CPU_NAME=generic (portable caches) LLVM cannot emit PEXT: the loop must be
    chosen, whatever this host has."""
    import os
    import subprocess
    import sys
    code = "from pccodec.intrinsics import HAS_FAST_PEXT; print(HAS_FAST_PEXT)"
    env = dict(os.environ, NUMBA_CPU_NAME="generic")
    env.pop("NUMBA_CPU_FEATURES", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
    env["NUMBA_CPU_FEATURES"] = "+bmi2,+popcnt"
    env["NUMBA_CPU_NAME"] = "skylake"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "True"


def _plain_window(pred: dict, x: int, y: int, z: int) -> int:
    m, o = 0, 0
    for a in (-1, 0, 1):
        for b in (-1, 0, 1):
            for c in (-1, 0, 1):
                m |= int(oc.CONTRIB[o, pred.get((x + a, y + b, z + c), 0)])
                o += 1
    return m


@pytest.mark.parametrize("seed, span", [(0, 6), (1, 40), (2, 1 << 12), (3, 1)])
def test_dense_prediction_windows_match_hashed_and_plain(seed, span, monkeypatch):
    # Dense grid (small boxes), the hash fallback (a box over the limit), nodes outside the
    # prediction's box, and an empty prediction.
    rng = np.random.default_rng(seed)
    p = np.unique(rng.integers(0, span, size=(300, 3)), axis=0)
    px, py, pz = (np.ascontiguousarray(p[:, i]) for i in range(3))
    pocc = rng.integers(1, 256, size=len(p)).astype(np.uint8)
    n = rng.integers(-2, span + 2, size=(200, 3))
    nx, ny, nz = (np.ascontiguousarray(n[:, i]) for i in range(3))
    dense = oc.pred_windows(px, py, pz, pocc, nx, ny, nz)
    hashed = oc.pred_windows_hashed(px, py, pz, pocc, nx, ny, nz)
    pred = {tuple(map(int, c)): int(o) for c, o in zip(p, pocc)}
    plain = [_plain_window(pred, *map(int, c)) for c in n]
    assert [int(v) for v in dense] == plain and [int(v) for v in hashed] == plain
    e = np.zeros(0, np.int64)
    assert not oc.pred_windows(e, e, e, np.zeros(0, np.uint8), nx, ny, nz).any()
    assert (span ** 3 > oc.DENSE_MAX_CELLS) == (seed == 2)

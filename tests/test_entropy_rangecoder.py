"""The range-coder kernels against the plain-Python reference, bit-exact on random inputs."""
import numpy as np
import pytest
from numba import njit

from pccodec.entropy import rangecoder as rc
from pccodec.entropy.reference import RefDecoder, RefEncoder, RefModel


@njit(cache=True)
def _encode_kernel(ctxs, bits, uints, model, st, buf):
    for i in range(bits.shape[0]):
        rc.enc_bit(st, buf, model, ctxs[i], bits[i])
        if i % 7 == 0:
            rc.enc_uint(st, buf, model, 0, 4, uints[i])
        if i % 11 == 0:
            for k in range(9, -1, -1):            # ten bypass bits, as dec_bypass reads them
                rc.enc_bit_p(st, buf, 32768, (uints[i] >> k) & 1)
    return rc.enc_finish(st, buf)


@njit(cache=True)
def _record_kernel(ctxs, bits, uints, model, st, buf, block):
    """The same symbols as _encode_kernel, recorded (rc.record_*) in blocks of `block` places
    that enc_run codes whenever the next symbol group might not fit."""
    probs = np.empty(block, dtype=np.uint16)
    rbits = np.empty(block, dtype=np.uint8)
    t = 0
    for i in range(bits.shape[0]):
        if t > block - (1 + rc.RECORD_UINT_MAX + 10):
            rc.enc_run(st, buf, probs, rbits, t)
            t = 0
        t = rc.record_bit(probs, rbits, t, model, ctxs[i], bits[i])
        if i % 7 == 0:
            t = rc.record_uint(probs, rbits, t, model, 0, 4, uints[i])
        if i % 11 == 0:
            for k in range(9, -1, -1):
                t = rc.record_bit_p(probs, rbits, t, 32768, (uints[i] >> k) & 1)
    rc.enc_run(st, buf, probs, rbits, t)
    return rc.enc_finish(st, buf)


@njit(cache=True)
def _decode_kernel(data, n, model):
    n_ctx = model.shape[0]
    st = rc.dec_init(data, 0, data.shape[0])
    ctxs = np.empty(n, dtype=np.int64)
    bits = np.empty(n, dtype=np.int64)
    uints = np.zeros(n, dtype=np.int64)
    rng_state = 0
    for i in range(n):
        # The decoder must know the context before the bit: reproduce the test's ctx rule.
        ctx = rng_state % n_ctx
        ctxs[i] = ctx
        bits[i] = rc.dec_bit(st, data, model, ctx)
        rng_state = (rng_state * 1103515245 + 12345 + bits[i]) % 2147483648
        if i % 7 == 0:
            uints[i] = rc.dec_uint(st, data, model, 0, 4, 40)
        if i % 11 == 0:
            rc.dec_bypass(st, data, 10)
    return bits, uints, st[4]


def _encode(ctxs, bits, uints, n_ctx, buf):
    """The kernels run on the codec's own model layout (rc.new_model)."""
    return _encode_kernel(ctxs, bits, uints, rc.new_model(n_ctx), rc.new_encoder_state(), buf)


def _make_symbols(seed, n, n_ctx):
    rng = np.random.default_rng(seed)
    skew = rng.uniform(0.02, 0.98, size=n_ctx)
    ctxs = np.empty(n, dtype=np.int64)
    bits = np.empty(n, dtype=np.int64)
    state = 0
    for i in range(n):
        ctx = state % n_ctx
        ctxs[i] = ctx
        bits[i] = int(rng.random() < skew[ctx])
        state = (state * 1103515245 + 12345 + int(bits[i])) % 2147483648
    uints = rng.geometric(0.05, size=n).astype(np.int64) - 1
    uints[::13] = rng.integers(0, 1 << 20, size=uints[::13].shape[0])
    return ctxs, bits, uints


def _reference_encode(ctxs, bits, uints, n_ctx):
    enc, model = RefEncoder(), RefModel(n_ctx)
    for i in range(bits.shape[0]):
        enc.bit(model, int(ctxs[i]), int(bits[i]))
        if i % 7 == 0:
            enc.uint(model, 0, 4, int(uints[i]))
        if i % 11 == 0:
            enc.bypass(int(uints[i]) & 0x3FF, 10)
    return enc.finish()


@pytest.mark.parametrize("seed", range(6))
def test_kernel_matches_reference(seed):
    n, n_ctx = 3000, 24
    ctxs, bits, uints = _make_symbols(seed, n, n_ctx)
    buf = np.zeros(n * 4 + 64, dtype=np.uint8)
    size = _encode(ctxs, bits, uints, n_ctx, buf)
    ref = _reference_encode(ctxs, bits, uints, n_ctx)
    assert bytes(buf[:size]) == ref

    dbits, duints, overrun = _decode_kernel(np.frombuffer(ref, dtype=np.uint8), n,
                                           rc.new_model(n_ctx))
    assert np.array_equal(dbits, bits)
    assert np.array_equal(duints[::7], uints[::7])
    assert overrun == 0

    dec, model = RefDecoder(ref), RefModel(n_ctx)
    for i in range(n):
        assert dec.bit(model, int(ctxs[i])) == bits[i]
        if i % 7 == 0:
            assert dec.uint(model, 0, 4) == uints[i]
        if i % 11 == 0:
            dec.bypass(10)


@pytest.mark.parametrize("seed,block", [(0, 200), (1, 1000), (2, 1 << 16)])
def test_recorded_bits_code_the_same_bytes(seed, block):
    """Modelling first and coding after (the colour encoders' way) writes what coding bit by
    bit writes, whatever the block size; values up to 2^62 exercise the longest uint."""
    n, n_ctx = 3000, 24
    ctxs, bits, uints = _make_symbols(seed, n, n_ctx)
    uints[::17] = np.random.default_rng(seed).integers(0, 1 << 62, size=uints[::17].shape[0])
    buf = np.zeros(n * 8 + 64, dtype=np.uint8)
    size = _encode(ctxs, bits, uints, n_ctx, buf)
    rbuf = np.zeros_like(buf)
    rsize = _record_kernel(ctxs, bits, uints, rc.new_model(n_ctx), rc.new_encoder_state(), rbuf,
                           block)
    assert rsize == size and bytes(rbuf[:rsize]) == bytes(buf[:size])
    assert bytes(buf[:size]) == _reference_encode(ctxs, bits, uints, n_ctx)


def test_skewed_source_compresses_near_entropy():
    rng = np.random.default_rng(1)
    n = 20000
    bits = (rng.random(n) < 0.05).astype(np.int64)
    enc, model = RefEncoder(), RefModel(1)
    for b in bits:
        enc.bit(model, 0, int(b))
    size = len(enc.finish())
    entropy = -(0.05 * np.log2(0.05) + 0.95 * np.log2(0.95)) * n / 8
    assert size < entropy * 1.06 + 8


def test_small_buffer_reports_needed_size():
    ctxs, bits, uints = _make_symbols(0, 2000, 8)
    small = np.zeros(16, dtype=np.uint8)
    need = _encode(ctxs, bits, uints, 8, small)
    assert need > 16
    big = np.zeros(need, dtype=np.uint8)
    assert _encode(ctxs, bits, uints, 8, big) == need
    assert bytes(big[:16]) == bytes(small)


def test_zigzag_roundtrip():
    for v in range(-1000, 1000):
        u = rc.zigzag(v)
        assert u >= 0 and rc.unzigzag(u) == v

"""Binary range coder with adaptive two-speed context models, as numba kernels.

Encoder state `est` (int64[5]): low, range, cache, cache_size, pos. Bytes go to `buf`; writes past
its end are counted but dropped, so a caller that sees `pos > len(buf)` retries with a bigger buffer.
Decoder state `dst` (int64[5]): code, range, pos, end, overrun. Reading past `end` yields zero
bytes and counts `overrun`; callers check it once per structure (a sticky error, as in dav1d).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .model_common import (COUNT_MAX, F_COUNT, F_FAST, F_SLOW, FAST_SHIFT, INIT_BYTES, PROB_BITS,
                           PROB_HALF, PROB_MAX, PROB_MIN, RANGE_INIT, RANGE_TOP, SLOW_SHIFT)

E_LOW, E_RANGE, E_CACHE, E_CSIZE, E_POS = 0, 1, 2, 3, 4
D_CODE, D_RANGE, D_POS, D_END, D_OVER = 0, 1, 2, 3, 4


def new_model(n_contexts: int) -> np.ndarray:
    """A fresh model array: every context at probability 1/2, count 0 (see model_common)."""
    row = np.zeros(4, dtype=np.uint16)
    row[F_FAST] = row[F_SLOW] = PROB_HALF
    return np.full(n_contexts, row.view(np.uint64)[0], dtype=np.uint64).view(np.uint16).reshape(
        n_contexts, 4)


def new_encoder_state() -> np.ndarray:
    st = np.zeros(5, dtype=np.int64)
    st[E_RANGE] = RANGE_INIT
    st[E_CSIZE] = 1
    return st


@njit(cache=True, inline="always")
def model_p1(model, ctx):
    # int64 first: with uint16 rows numba would otherwise type the sum unsigned, and an
    # unsigned times a signed integer as a float
    p = (np.int64(model[ctx, F_FAST]) + np.int64(model[ctx, F_SLOW])) >> 1
    if p < PROB_MIN:
        p = PROB_MIN
    elif p > PROB_MAX:
        p = PROB_MAX
    return p


@njit(cache=True, inline="always")
def model_update(model, ctx, bit):
    n = np.int64(model[ctx, F_COUNT])
    sf = n + 1 if n + 1 < FAST_SHIFT else FAST_SHIFT
    ss = n + 1 if n + 1 < SLOW_SHIFT else SLOW_SHIFT
    target = bit << PROB_BITS
    model[ctx, F_FAST] += (target - model[ctx, F_FAST]) >> sf
    model[ctx, F_SLOW] += (target - model[ctx, F_SLOW]) >> ss
    if n < COUNT_MAX:
        model[ctx, F_COUNT] = n + 1


@njit(cache=True, inline="always")
def _shift_low_local(low, cache, csize, pos, buf):
    """Move the top byte of `low` out (through the carry cache) on local state: returns
    (low, cache, csize, pos)."""
    if low < 0xFF000000 or low >= 0x100000000:
        carry = low >> 32
        temp = cache
        while True:
            if pos < buf.shape[0]:
                buf[pos] = (temp + carry) & 0xFF
            pos += 1
            temp = 0xFF
            csize -= 1
            if csize == 0:
                break
        cache = (low >> 24) & 0xFF
    return (low & 0x00FFFFFF) << 8, cache, csize + 1, pos


@njit(cache=True, nogil=True)
def _shift_low(st, buf):
    st[E_LOW], st[E_CACHE], st[E_CSIZE], st[E_POS] = _shift_low_local(
        st[E_LOW], st[E_CACHE], st[E_CSIZE], st[E_POS], buf)


@njit(cache=True, inline="always")
def enc_bit_p(st, buf, p1, bit):
    """Code `bit` with probability p1/65536 of being 1."""
    bound = (st[E_RANGE] >> PROB_BITS) * p1
    if bit:
        st[E_RANGE] = bound
    else:
        st[E_LOW] += bound
        st[E_RANGE] -= bound
    while st[E_RANGE] < RANGE_TOP:
        st[E_RANGE] <<= 8
        _shift_low(st, buf)


@njit(cache=True, inline="always")
def enc_bit(st, buf, model, ctx, bit):
    """Code `bit` with context `ctx` of `model`, then adapt the context."""
    enc_bit_p(st, buf, model_p1(model, ctx), bit)
    model_update(model, ctx, bit)


@njit(cache=True, nogil=True)
def enc_run(st, buf, probs, bits, n):
    """Code bits[0:n], bit t with probability probs[t]/65536 of being 1: the same bytes as n
    enc_bit_p calls, with the coder state held in registers (a caller that knows its bits and
    probabilities ahead, such as the geometry encoder, models first and codes after)."""
    low = st[E_LOW]
    rng = st[E_RANGE]
    cache = st[E_CACHE]
    csize = st[E_CSIZE]
    pos = st[E_POS]
    for t in range(n):
        bound = (rng >> PROB_BITS) * np.int64(probs[t])
        if bits[t]:
            rng = bound
        else:
            low += bound
            rng -= bound
        while rng < RANGE_TOP:
            rng <<= 8
            low, cache, csize, pos = _shift_low_local(low, cache, csize, pos, buf)
    st[E_LOW] = low
    st[E_RANGE] = rng
    st[E_CACHE] = cache
    st[E_CSIZE] = csize
    st[E_POS] = pos


# Modelling first and coding after (enc_run) is about twice as fast as coding each bit as it
# is modelled (measured on loot's lossless colour: 0.43 -> 0.25 s a frame). A kernel records
# (probability, bit) pairs in a block of RECORD_BLOCK places, and runs the coder over the block
# whenever what it may record next would not fit.
RECORD_BLOCK = 1 << 16
RECORD_UINT_MAX = 2 * 63 + 1       # places record_uint may take (a 63-bit value)


@njit(cache=True, inline="always")
def record_bit_p(probs, bits, t, p1, bit):
    """Record `bit` with probability p1/65536 of a 1 at place t; returns t + 1."""
    probs[t] = p1
    bits[t] = bit
    return t + 1


@njit(cache=True, inline="always")
def record_bit(probs, bits, t, model, ctx, bit):
    """Record `bit` with context `ctx` of `model` at place t, then adapt the context;
    returns t + 1."""
    t = record_bit_p(probs, bits, t, model_p1(model, ctx), bit)
    model_update(model, ctx, bit)
    return t


@njit(cache=True, inline="always")
def record_uint(probs, bits, t, model, ctx0, n_prefix_ctx, value):
    """enc_uint recorded from place t (at most RECORD_UINT_MAX places); returns the next place."""
    v = value + 1
    nb = 0
    while (v >> (nb + 1)) != 0:
        nb += 1
    for i in range(nb):
        t = record_bit(probs, bits, t, model,
                       ctx0 + (i if i < n_prefix_ctx - 1 else n_prefix_ctx - 1), 1)
    t = record_bit(probs, bits, t, model, ctx0 + (nb if nb < n_prefix_ctx - 1 else n_prefix_ctx - 1),
                   0)
    for i in range(nb - 1, -1, -1):
        t = record_bit_p(probs, bits, t, PROB_HALF, (v >> i) & 1)
    return t


@njit(cache=True, nogil=True)
def enc_finish(st, buf):
    """Flush; returns the number of bytes the stream needs (may exceed len(buf): retry)."""
    for _ in range(5):
        _shift_low(st, buf)
    return st[E_POS]


@njit(cache=True, nogil=True)
def _next_byte(st, data):
    pos = st[D_POS]
    st[D_POS] = pos + 1
    if pos < st[D_END]:
        return np.int64(data[pos])
    st[D_OVER] += 1
    return np.int64(0)


@njit(cache=True, nogil=True)
def dec_init(data, start, end):
    """Decoder state reading data[start:end]."""
    st = np.zeros(5, dtype=np.int64)
    st[D_POS] = start
    st[D_END] = end
    st[D_RANGE] = RANGE_INIT
    code = 0
    for _ in range(INIT_BYTES):
        code = ((code << 8) | _next_byte(st, data)) & 0xFFFFFFFF
    st[D_CODE] = code
    return st


@njit(cache=True, inline="always")
def dec_bit_p(st, data, p1):
    code, rng, pos, end, over = dec_state_load(st)
    bit, code, rng, pos, over = dec_bit_local(data, code, rng, pos, end, over, p1)
    dec_state_store(st, code, rng, pos, over)
    return bit


@njit(cache=True, inline="always")
def dec_bit_local(data, code, rng, pos, end, over, p1):
    """dec_bit_p on state held in local variables (a hot loop loads it from the state array
    once, see dec_state_load / dec_state_store): returns (bit, code, rng, pos, over)."""
    bound = (rng >> PROB_BITS) * p1
    if code < bound:
        rng = bound
        bit = 1
    else:
        code -= bound
        rng -= bound
        bit = 0
    while rng < RANGE_TOP:
        rng <<= 8
        byte = np.int64(0)
        if pos < end:
            byte = np.int64(data[pos])
        else:
            over += 1
        pos += 1
        code = ((code << 8) | byte) & 0xFFFFFFFF
    return bit, code, rng, pos, over


@njit(cache=True, inline="always")
def dec_bit_ctx_local(data, code, rng, pos, end, over, model, ctx):
    """dec_bit on local state (see dec_bit_local): returns (bit, code, rng, pos, over)."""
    bit, code, rng, pos, over = dec_bit_local(data, code, rng, pos, end, over,
                                              model_p1(model, ctx))
    model_update(model, ctx, bit)
    return bit, code, rng, pos, over


@njit(cache=True, inline="always")
def dec_state_load(st):
    """(code, rng, pos, end, over) of a decoder state array, for dec_bit_local."""
    return st[D_CODE], st[D_RANGE], st[D_POS], st[D_END], st[D_OVER]


@njit(cache=True, inline="always")
def dec_state_store(st, code, rng, pos, over):
    st[D_CODE] = code
    st[D_RANGE] = rng
    st[D_POS] = pos
    st[D_OVER] = over


@njit(cache=True, inline="always")
def dec_bit(st, data, model, ctx):
    bit = dec_bit_p(st, data, model_p1(model, ctx))
    model_update(model, ctx, bit)
    return bit


@njit(cache=True, nogil=True)
def dec_bypass(st, data, nbits):
    v = 0
    for _ in range(nbits):
        v = (v << 1) | dec_bit_p(st, data, PROB_HALF)
    return v


# Adaptive Exp-Golomb for unsigned integers: the unary prefix (number of suffix bits) is coded
# with contexts ctx0 + min(i, n_prefix_ctx - 1); the suffix bits are bypass-coded.
@njit(cache=True, nogil=True)
def enc_uint(st, buf, model, ctx0, n_prefix_ctx, value):
    """Code `value` (the binarisation is record_uint's)."""
    probs = np.empty(RECORD_UINT_MAX, dtype=np.uint16)
    bits = np.empty(RECORD_UINT_MAX, dtype=np.uint8)
    enc_run(st, buf, probs, bits, record_uint(probs, bits, 0, model, ctx0, n_prefix_ctx, value))


@njit(cache=True, nogil=True)
def dec_uint(st, data, model, ctx0, n_prefix_ctx, max_bits):
    """Inverse of enc_uint; a prefix longer than `max_bits` marks the stream corrupt (returns -1)."""
    nb = 0
    while dec_bit(st, data, model, ctx0 + (nb if nb < n_prefix_ctx - 1 else n_prefix_ctx - 1)):
        nb += 1
        if nb > max_bits:
            return -1
    return ((1 << nb) | dec_bypass(st, data, nb)) - 1


@njit(cache=True, inline="always")
def zigzag(v):
    """Signed → unsigned: 0, -1, 1, -2 ... → 0, 1, 2, 3 ..."""
    return 2 * v if v >= 0 else -2 * v - 1


@njit(cache=True, inline="always")
def unzigzag(u):
    return u >> 1 if (u & 1) == 0 else -((u + 1) >> 1)

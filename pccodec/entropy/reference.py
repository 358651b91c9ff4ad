"""Plain-Python reference of the range coder and context model (the checkasm-style twin of
rangecoder.py). Written for clarity, not speed: tests compare its bytes with the kernels'."""
from __future__ import annotations

from .mixer import APM_RATE, LR_SHIFT, STRETCH, STRETCH_MAX, W_INIT, W_SHIFT, _squash_py
from .model_common import (COUNT_MAX, FAST_SHIFT, PROB_BITS, PROB_HALF, PROB_MAX, PROB_MIN,
                           RANGE_INIT, RANGE_TOP, SLOW_SHIFT)


class RefModel:
    """n contexts, each [fast, slow, count]."""

    def __init__(self, n: int) -> None:
        self.ctx = [[PROB_HALF, PROB_HALF, 0] for _ in range(n)]

    def p1(self, i: int) -> int:
        fast, slow, _ = self.ctx[i]
        return min(max((fast + slow) // 2, PROB_MIN), PROB_MAX)

    def update(self, i: int, bit: int) -> None:
        c = self.ctx[i]
        n = c[2]
        target = bit * (1 << PROB_BITS)
        c[0] += (target - c[0]) // (1 << min(n + 1, FAST_SHIFT))
        c[1] += (target - c[1]) // (1 << min(n + 1, SLOW_SHIFT))
        c[2] = min(n + 1, COUNT_MAX)


class RefEncoder:
    def __init__(self) -> None:
        self.low = 0
        self.range = RANGE_INIT
        self.cache = 0
        self.pending = 1          # bytes held back: the cache byte plus any 0xFF run
        self.out = bytearray()

    def _shift_low(self) -> None:
        if self.low < 0xFF000000 or self.low >= 1 << 32:
            carry = self.low >> 32
            self.out.append((self.cache + carry) & 0xFF)
            self.out.extend([(0xFF + carry) & 0xFF] * (self.pending - 1))
            self.pending = 0
            self.cache = (self.low >> 24) & 0xFF
        self.pending += 1
        self.low = (self.low & 0x00FFFFFF) << 8

    def bit_p(self, p1: int, bit: int) -> None:
        bound = (self.range >> PROB_BITS) * p1
        if bit:
            self.range = bound
        else:
            self.low += bound
            self.range -= bound
        while self.range < RANGE_TOP:
            self.range <<= 8
            self._shift_low()

    def bit(self, model: RefModel, ctx: int, bit: int) -> None:
        self.bit_p(model.p1(ctx), bit)
        model.update(ctx, bit)

    def bypass(self, value: int, nbits: int) -> None:
        for i in reversed(range(nbits)):
            self.bit_p(PROB_HALF, (value >> i) & 1)

    def uint(self, model: RefModel, ctx0: int, nctx: int, value: int) -> None:
        v = value + 1
        nb = v.bit_length() - 1
        for i in range(nb):
            self.bit(model, ctx0 + min(i, nctx - 1), 1)
        self.bit(model, ctx0 + min(nb, nctx - 1), 0)
        self.bypass(v, nb)

    def finish(self) -> bytes:
        for _ in range(5):
            self._shift_low()
        return bytes(self.out)


class RefDecoder:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0
        self.overrun = 0
        self.range = RANGE_INIT
        self.code = 0
        for _ in range(5):
            self.code = ((self.code << 8) | self._byte()) & 0xFFFFFFFF

    def _byte(self) -> int:
        if self.pos < len(self.data):
            b = self.data[self.pos]
        else:
            b = 0
            self.overrun += 1
        self.pos += 1
        return b

    def bit_p(self, p1: int) -> int:
        bound = (self.range >> PROB_BITS) * p1
        if self.code < bound:
            self.range = bound
            bit = 1
        else:
            self.code -= bound
            self.range -= bound
            bit = 0
        while self.range < RANGE_TOP:
            self.range <<= 8
            self.code = ((self.code << 8) | self._byte()) & 0xFFFFFFFF
        return bit

    def bit(self, model: RefModel, ctx: int) -> int:
        b = self.bit_p(model.p1(ctx))
        model.update(ctx, b)
        return b

    def bypass(self, nbits: int) -> int:
        v = 0
        for _ in range(nbits):
            v = (v << 1) | self.bit_p(PROB_HALF)
        return v

    def uint(self, model: RefModel, ctx0: int, nctx: int, max_bits: int | None = None) -> int:
        """Adaptive Exp-Golomb; -1 when the prefix passes max_bits (as dec_uint)."""
        nb = 0
        while self.bit(model, ctx0 + min(nb, nctx - 1)):
            nb += 1
            if max_bits is not None and nb > max_bits:
                return -1
        return ((1 << nb) | self.bypass(nb)) - 1


class RefMixer:
    """Plain-Python twin of mixer.py: logistic mixing with integer weights."""

    def __init__(self, n_sets: int, n_inputs: int) -> None:
        self.w = [[W_INIT] * n_inputs for _ in range(n_sets)]

    @staticmethod
    def stretch(p16: int) -> int:
        return int(STRETCH[p16 >> 4])

    def mix(self, sel: int, s: list[int]) -> int:
        dot = sum(w * x for w, x in zip(self.w[sel], s)) >> W_SHIFT
        return _squash_py(max(-STRETCH_MAX, min(STRETCH_MAX, dot)))

    def update(self, sel: int, s: list[int], p12: int, bit: int) -> None:
        err = (bit << 12) - p12
        w = self.w[sel]                 # only the first len(s) weights are in use
        w[:len(s)] = [wk + ((x * err) >> LR_SHIFT) for wk, x in zip(w, s)]

    @staticmethod
    def to_p16(p12: int) -> int:
        return min(max(p12 << 4, PROB_MIN), PROB_MAX)


class RefApm:
    """Plain-Python twin of the adaptive probability map in mixer.py (tables made on first use,
    so that a large, mostly unused APM stays cheap)."""

    def __init__(self, n: int) -> None:
        self.rate = APM_RATE
        self.n = n
        self.fresh = [_squash_py((k - 16) * 128) * 16 for k in range(33)]
        self.t: dict[int, list[int]] = {}

    def _row(self, c: int) -> list[int]:
        if not 0 <= c < self.n:
            raise IndexError(c)
        return self.t.setdefault(c, list(self.fresh))

    def refine(self, c: int, p12: int) -> tuple[int, int]:
        row = self._row(c)
        s = int(STRETCH[p12]) + 2048
        lo, w = s // 128, s % 128
        return (row[lo] * (128 - w) + row[lo + 1] * w) // 128, lo + w // 64

    def update(self, c: int, knot: int, bit: int) -> None:
        row = self._row(c)
        row[knot] += ((bit << 16) - row[knot]) >> self.rate

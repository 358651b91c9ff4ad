"""Decoder of the Morton Haar colour (docs/fast-profile.md §3), the fast profile's colour:
coefficients decoded with one adaptive context per bit, then the inverse S-transform and the
inverse YCoCg-R, each a pass over arrays. Imports nothing from the encoder side."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy import rangecoder as rc
from ..entropy.model_common import OVERRUN_SLACK
from ..errors import CorruptStreamError
from . import colour_common as cc
from . import fast_colour_common as fc
from .predictive_common import rgb_to_ycocg, ycocg_inverse


@njit(cache=True, nogil=True)
def decode_coefficients_kernel(data, start, m, off, step_y, step_c, model):
    """q of every pair (levels K..1, pairs in order, channels 0..2; a channel whose step at a
    level is 0 codes none there); returns (q, overrun, ok)."""
    K = m.shape[0] - 1
    q = np.zeros((off[K], 3), dtype=np.int64)
    st = rc.dec_init(data, start, data.shape[0])
    code, rng, pos, end, over = rc.dec_state_load(st)
    for k in range(K, 0, -1):
        o = off[k - 1]
        npairs = m[k - 1] // 2
        po = off[k]
        ppairs = m[k] // 2 if k < K else 0
        for i in range(npairs):
            for ch in range(3):
                if (step_y[k - 1] if ch == 0 else step_c[k - 1]) == 0:
                    continue
                prev = fc.clamp2(q[o + i - 1, ch]) if i > 0 else 0
                par = fc.clamp2(q[po + (i >> 1), ch]) if (i >> 1) < ppairs else 0
                nz, code, rng, pos, over = rc.dec_bit_ctx_local(
                    data, code, rng, pos, end, over, model, fc.zero_context(k, ch, prev, par))
                if not nz:
                    continue
                neg, code, rng, pos, over = rc.dec_bit_ctx_local(
                    data, code, rng, pos, end, over, model, fc.CTX_SIGN + ch)
                rc.dec_state_store(st, code, rng, pos, over)
                a = rc.dec_uint(st, data, model, fc.mag_context(k, ch), fc.MAG_PREFIX_CTX,
                                fc.MAG_MAX_BITS)
                code, rng, pos, end, over = rc.dec_state_load(st)
                if a < 0:
                    return q, over, False
                q[o + i, ch] = -(a + 1) if neg else a + 1
    return q, over, True


@njit(cache=True, nogil=True)
def inverse_haar(q, dc, m, off, step_y, step_c):
    """Inverse S-transform (§3): n×3 int64 values from the pairs' q and dc; ok False when a
    value leaves ±VALUE_LIMIT."""
    K = m.shape[0] - 1
    n = m[0]
    cur = np.empty((n, 3), dtype=np.int64)
    nxt = np.empty((n, 3), dtype=np.int64)
    for ch in range(3):
        cur[0, ch] = dc[ch]
    for k in range(K, 0, -1):
        mk = m[k - 1]
        npairs = mk // 2
        o = off[k - 1]
        for i in range(npairs):
            for ch in range(3):
                step = step_y[k - 1] if ch == 0 else step_c[k - 1]
                h = q[o + i, ch] * step
                u = cur[i, ch] - (h >> 1)
                nxt[2 * i, ch] = u
                nxt[2 * i + 1, ch] = u + h
        if mk & 1:
            for ch in range(3):
                nxt[mk - 1, ch] = cur[npairs, ch]
        cur, nxt = nxt, cur
    for i in range(n):
        for ch in range(3):
            if cur[i, ch] < -fc.VALUE_LIMIT or cur[i, ch] > fc.VALUE_LIMIT:
                return cur, False
    return cur, True


@njit(cache=True, nogil=True)
def ycocg_to_rgb8_clamped(ycc):
    """Inverse YCoCg-R, each channel clamped to 0..255 (lossy values may leave it)."""
    n = ycc.shape[0]
    out = np.empty((n, 3), dtype=np.uint8)
    for i in range(n):
        r, g, b = ycocg_inverse(ycc[i, 0], ycc[i, 1], ycc[i, 2])
        out[i, 0] = min(max(r, 0), 255)
        out[i, 1] = min(max(g, 0), 255)
        out[i, 2] = min(max(b, 0), 255)
    return out


def read_fast_colour_header(payload: bytes, n: int
                            ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, int]:
    """(ref_mode, step_y, step_c, dc, body start) of a fast colour payload (§3)."""
    where = {"chunk": "COLR"}
    if len(payload) < fc.HEADER_FIXED:
        raise CorruptStreamError("colour payload shorter than its header", offset=0, **where)
    ref_mode, k = payload[0], payload[1]
    if ref_mode not in (fc.REF_INTRA, fc.REF_CARRIED):
        raise CorruptStreamError(f"colour reference mode {ref_mode} not legal", offset=0,
                                 **where)
    if k != fc.n_levels(n):
        raise CorruptStreamError(f"colour payload has {k} levels, {n} points need "
                                 f"{fc.n_levels(n)}", offset=1, **where)
    body = fc.HEADER_FIXED + 4 * k + fc.DC_BYTES
    if len(payload) < body:
        raise CorruptStreamError("colour payload ends inside its header", offset=len(payload),
                                 **where)
    steps = np.frombuffer(payload[2:2 + 4 * k], dtype="<u2").astype(np.int64).reshape(-1, 2)
    dc = np.frombuffer(payload[2 + 4 * k:body], dtype="<i2").astype(np.int64)
    return ref_mode, steps[:, 0].copy(), steps[:, 1].copy(), dc, body


def fast_colour_description(payload: bytes) -> str:
    """One line from the header alone, e.g. 'haar 20 levels +ref'; 'unknown' if unreadable."""
    if len(payload) < fc.HEADER_FIXED or payload[0] not in (fc.REF_INTRA, fc.REF_CARRIED):
        return "unknown"
    return f"haar {payload[1]} levels" + (" +ref" if payload[0] == fc.REF_CARRIED else "")


def decode_fast_colours(voxels: np.ndarray, payload: bytes, depth: int,
                        reference: np.ndarray | None = None) -> np.ndarray:
    """N×3 uint8 RGB for `voxels` (as encoded); `reference`: the colours carried from the
    prediction (predicted frames)."""
    v = cc.check_voxels(voxels, depth)
    n = v.shape[0]
    payload = bytes(payload)
    ref_mode, step_y, step_c, dc, body = read_fast_colour_header(payload, n)
    if ref_mode == fc.REF_CARRIED and reference is None:
        raise CorruptStreamError("colour payload codes against reference colours, but the "
                                 "frame has none", chunk="COLR", offset=0)
    if n == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    order, _ = cc.decode_order(v, depth)
    m, off = fc.level_layout(n)
    data = np.frombuffer(payload, dtype=np.uint8)
    q, overrun, ok = decode_coefficients_kernel(data, body, m, off, step_y, step_c,
                                                rc.new_model(fc.N_COLOUR_CONTEXTS))
    if not ok:
        raise CorruptStreamError("colour coefficient magnitude prefix too long", chunk="COLR")
    if overrun > OVERRUN_SLACK:
        raise CorruptStreamError(f"colour payload ends {overrun} bytes early", chunk="COLR",
                                 offset=len(payload))
    ycc, ok = inverse_haar(q, dc, m, off, step_y, step_c)
    if not ok:
        raise CorruptStreamError("colour value out of range", chunk="COLR")
    if ref_mode == fc.REF_CARRIED:
        ycc += rgb_to_ycocg(cc.in_decode_order(np.asarray(reference), order))
    return cc.from_decode_order(ycocg_to_rgb8_clamped(ycc), order)

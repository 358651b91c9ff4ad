"""Encoder of the Morton Haar colour (docs/fast-profile.md §3)."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy import rangecoder as rc
from . import colour_common as cc
from . import fast_colour_common as fc
from .predictive_common import rgb_to_ycocg

DROP_FRACTION = 256             # a lossy level with fewer nonzero coefficients codes none
DEADZONE = 3                    # rounding offset step/DEADZONE below one half: small details
                                # go to zero (informative: the encoder's choice)


def qp_steps(qp: int, k: int, chroma: bool) -> np.ndarray:
    """Steps of levels 1..k: the finest delta = 2^((qp - 4) / 6) (qp 4 → 1; chroma 6 qp
    coarser), each coarser level's delta / sqrt(2) (the S-transform's detail gain), at least
    1. qp 0: lossless (every step 1)."""
    if qp == 0:
        return np.ones(k, dtype=np.int64)
    delta = 2.0 ** ((qp + (6 if chroma else 0) - 4) / 6)
    return np.array([max(1, round(delta * 2.0 ** (-j / 2))) for j in range(k)], dtype=np.int64)


@njit(cache=True, nogil=True)
def forward_haar(values, m, off, step_y, step_c, deadzone):
    """S-transform with each detail quantised (q) as it is formed; returns (q, dc)."""
    K = m.shape[0] - 1
    cur = values.copy()
    q = np.zeros((off[K], 3), dtype=np.int64)
    for k in range(1, K + 1):
        mk = m[k - 1]
        npairs = mk // 2
        o = off[k - 1]
        nxt = np.empty((m[k], 3), dtype=np.int64)
        for i in range(npairs):
            for ch in range(3):
                step = step_y[k - 1] if ch == 0 else step_c[k - 1]
                u = cur[2 * i, ch]
                h = cur[2 * i + 1, ch] - u
                a = h if h >= 0 else -h
                qa = (deadzone * a + (deadzone - 2) * step // 2) // (deadzone * step) \
                    if step > 1 else a
                q[o + i, ch] = qa if h >= 0 else -qa
                nxt[i, ch] = u + (h >> 1)
        if mk & 1:
            for ch in range(3):
                nxt[npairs, ch] = cur[mk - 1, ch]
        cur = nxt
    return q, cur[0].copy()


@njit(cache=True, nogil=True)
def record_coefficients(q, m, off, step_y, step_c, model, probs, bits):
    """The decoder's order and contexts (§3); returns the number of places used."""
    K = m.shape[0] - 1
    t = 0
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
                v = q[o + i, ch]
                t = rc.record_bit(probs, bits, t, model, fc.zero_context(k, ch, prev, par),
                                  1 if v != 0 else 0)
                if v == 0:
                    continue
                t = rc.record_bit(probs, bits, t, model, fc.CTX_SIGN + ch, 1 if v < 0 else 0)
                t = rc.record_uint(probs, bits, t, model, fc.mag_context(k, ch),
                                   fc.MAG_PREFIX_CTX, (v if v > 0 else -v) - 1)
    return t


def _drop_levels(q: np.ndarray, off: np.ndarray, sy: np.ndarray, sc: np.ndarray, lossless: bool
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Steps with 0 for each level and channel group (luma, chroma) that codes no coefficient:
    none is nonzero, or (lossy) fewer than 1 in DROP_FRACTION, which are then zeroed."""
    sy, sc = sy.copy(), sc.copy()
    for k in range(len(sy)):
        rows = q[off[k]:off[k + 1]]
        for steps, cols in ((sy, [0]), (sc, [1, 2])):
            nz = int(np.count_nonzero(rows[:, cols]))
            if nz == 0 or (not lossless and nz * DROP_FRACTION < rows.shape[0] * len(cols)):
                rows[:, cols] = 0
                steps[k] = 0
    return sy, sc


def _code(q: np.ndarray, m: np.ndarray, off: np.ndarray, sy: np.ndarray, sc: np.ndarray
          ) -> bytes:
    nq = q.shape[0] * 3
    nz = int(np.count_nonzero(q))
    places = nq + nz * (2 + 2 * 40)
    probs = np.empty(places, dtype=np.uint16)
    bits = np.empty(places, dtype=np.uint8)
    t = record_coefficients(q, m, off, sy, sc, rc.new_model(fc.N_COLOUR_CONTEXTS), probs, bits)
    size = t // 4 + 64
    while True:
        st = rc.new_encoder_state()
        buf = np.zeros(size, dtype=np.uint8)
        rc.enc_run(st, buf, probs, bits, t)
        used = rc.enc_finish(st, buf)
        if used <= size:
            return buf[:used].tobytes()
        size = used + 64


def encode_fast_colours(voxels: np.ndarray, colours: np.ndarray, depth: int, qp: int = 0,
                        reference: np.ndarray | None = None) -> bytes:
    """The COLR payload of `colours` (N×3 uint8, in the voxels' order). qp 0 is lossless.
    With `reference` (the colours carried from the prediction) the smaller of the intra and
    the residual payload."""
    v = cc.check_voxels(voxels, depth)
    n = v.shape[0]
    order, _ = cc.decode_order(v, depth)
    ycc = rgb_to_ycocg(cc.in_decode_order(np.asarray(colours), order)).astype(np.int64)
    m, off = fc.level_layout(n)
    k = fc.n_levels(n)
    sy, sc = qp_steps(qp, k, False), qp_steps(qp, k, True)
    best = None
    modes = [(fc.REF_INTRA, ycc)]
    if reference is not None:
        ref = rgb_to_ycocg(cc.in_decode_order(np.asarray(reference), order)).astype(np.int64)
        modes.append((fc.REF_CARRIED, ycc - ref))
    for mode, values in modes:
        if n:
            q, dc = forward_haar(values, m, off, sy, sc, DEADZONE)
            ty, tc = _drop_levels(q, off, sy, sc, qp == 0)
            body = _code(q, m, off, ty, tc)
        else:
            dc, body, ty, tc = np.zeros(3, np.int64), b"", sy, sc
        head = np.stack([ty, tc], axis=1).astype("<u2").tobytes()
        payload = bytes([mode, k]) + head + dc.astype("<i2").tobytes() + body
        if best is None or len(payload) < len(best):
            best = payload
    return best

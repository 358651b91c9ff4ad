"""Plain-Python reference of every colour kernel, written from docs/colour-coding.md for clarity,
not speed. The tests run these and the numba kernels on the same small inputs and compare."""
from __future__ import annotations

from ..entropy.reference import RefDecoder, RefEncoder, RefModel
from . import colour_common as cc


def morton_code(x: int, y: int, z: int, depth: int) -> int:
    code = 0
    for b in reversed(range(depth)):
        code = (code << 3) | (((x >> b) & 1) << 2) | (((y >> b) & 1) << 1) | ((z >> b) & 1)
    return code


def neighbours(coords: list[tuple[int, int, int]]) -> list[list[tuple[int, int]]]:
    """For each voxel (in decode order), [(index, d2), ...] of its nearest earlier voxels."""
    where = {}
    out = []
    r = cc.SEARCH_RADIUS
    for i, (x, y, z) in enumerate(coords):
        found = []
        for dx in range(-r, r + 1):
            for dy in range(-r, r + 1):
                for dz in range(-r, r + 1):
                    q = where.get((x + dx, y + dy, z + dz))
                    if q is not None:
                        found.append((dx * dx + dy * dy + dz * dz, -q))
        found.sort()
        out.append([(-mq, d2) for d2, mq in found[:cc.K_NEIGHBOURS]])
        where[(x, y, z)] = i
    return out


def _predict(values, nbrs, ch, fallback):
    s = w = 0
    for q, d2 in nbrs:
        wt = int(cc.WEIGHT_BY_D2[d2])
        s += wt * values[q][ch]
        w += wt
    return fallback if w == 0 else (s + w // 2) // w


def _context(absres, nbrs, cross, ch):
    if nbrs:
        act = min((2 * sum(absres[q][ch] for q, _ in nbrs) // len(nbrs)).bit_length(), cc.N_ACT - 1)
    else:
        act = cc.N_ACT - 1
    if ch == 0:
        return act
    return cc.N_CTX_Y + (ch - 1) * cc.N_CTX_C + act * cc.N_CROSS + min(cross.bit_length(),
                                                                       cc.N_CROSS - 1)


def _encode_residual(enc, model, ctx, ch, r):
    enc.bit(model, cc.CTX_ZERO + ctx, int(r != 0))
    if r == 0:
        return
    enc.bit(model, cc.CTX_SIGN + ch, int(r < 0))
    m = abs(r) - 1
    for b in range(cc.UNARY_BINS):
        enc.bit(model, cc.CTX_MAG + ctx * cc.UNARY_BINS + b, int(m > b))
        if m <= b:
            return
    enc.uint(model, cc.CTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX, m - cc.UNARY_BINS)


def _decode_residual(dec, model, ctx, ch):
    if not dec.bit(model, cc.CTX_ZERO + ctx):
        return 0
    neg = dec.bit(model, cc.CTX_SIGN + ch)
    m = 0
    while m < cc.UNARY_BINS and dec.bit(model, cc.CTX_MAG + ctx * cc.UNARY_BINS + m):
        m += 1
    if m == cc.UNARY_BINS:
        m += dec.uint(model, cc.CTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX)
    return -(m + 1) if neg else m + 1


def encode_predictive(values, nbrs, use_nb: bool, default) -> bytes:
    """Range-coded body of the predictive method for values [[Y, Co, Cg], ...] in decode order."""
    enc, model = RefEncoder(), RefModel(cc.N_MODEL_DPCM)
    absres = []
    for i, v in enumerate(values):
        cross, row = 0, []
        for ch in range(3):
            fb = values[i - 1][ch] if i > 0 else default[ch]
            pred = _predict(values, nbrs[i], ch, fb) if use_nb else 0
            r = v[ch] - pred
            _encode_residual(enc, model, _context(absres, nbrs[i], cross, ch), ch, r)
            row.append(abs(r))
            cross += abs(r)
        absres.append(row)
    return enc.finish()


def decode_predictive(data: bytes, nbrs, use_nb: bool, default) -> list[list[int]]:
    dec, model = RefDecoder(data), RefModel(cc.N_MODEL_DPCM)
    values, absres = [], []
    for i in range(len(nbrs)):
        cross, row, absrow = 0, [], []
        values.append(row)
        for ch in range(3):
            fb = values[i - 1][ch] if i > 0 else default[ch]
            pred = _predict(values, nbrs[i], ch, fb) if use_nb else 0
            r = _decode_residual(dec, model, _context(absres, nbrs[i], cross, ch), ch)
            row.append(pred + r)
            absrow.append(abs(r))
            cross += abs(r)
        absres.append(absrow)
    return values

"""Plain-Python reference of every colour kernel, written from docs/colour-coding.md for clarity,
not speed. The tests run these and the numba kernels on the same small inputs and compare."""
from __future__ import annotations

import math

from ..entropy.reference import RefDecoder, RefEncoder, RefModel
from . import colour_common as cc


def morton_code(x: int, y: int, z: int, depth: int) -> int:
    code = 0
    for b in reversed(range(depth)):
        code = (code << 3) | (((x >> b) & 1) << 2) | (((y >> b) & 1) << 1) | ((z >> b) & 1)
    return code


def ycocg_to_rgb(y: int, co: int, cg: int) -> tuple[int, int, int]:
    t = y - (cg >> 1)
    b = t - (co >> 1)
    return b + co, cg + t, b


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


# --- RAHT (lossy method) --------------------------------------------------------------------
def raht_pairs(codes: list[int], depth: int) -> list[tuple[int, int, int, int]]:
    """All merges (level, s, mid, e), bottom-up: at level b, neighbouring nodes whose codes agree
    above bit b merge; a node is the range of leaves [s, e) it covers."""
    nodes = [(s, s + 1) for s in range(len(codes))]
    out = []
    for b in range(3 * depth):
        merged, i = [], 0
        while i < len(nodes):
            if i + 1 < len(nodes) and \
                    codes[nodes[i][0]] >> (b + 1) == codes[nodes[i + 1][0]] >> (b + 1):
                out.append((b, nodes[i][0], nodes[i + 1][0], nodes[i + 1][1]))
                merged.append((nodes[i][0], nodes[i + 1][1]))
                i += 2
            else:
                merged.append(nodes[i])
                i += 1
        nodes = merged
    return out


def raht_forward(values, pairs):
    """Bottom-up analysis: h = right mean − left mean, parent mean rounded (floor of + w/2)."""
    mean = [list(v) for v in values]
    h = []
    for _, s, mid, e in pairs:
        w1, w2, w = mid - s, e - mid, e - s
        h.append([mean[mid][ch] - mean[s][ch] for ch in range(3)])
        mean[s] = [(w1 * mean[s][ch] + w2 * mean[mid][ch] + w // 2) // w for ch in range(3)]
    return h, (mean[0] if mean else [0, 0, 0])


def _coef_step(step: int, w1: int, w2: int) -> int:
    ratio = math.isqrt(((w1 + w2) << (2 * cc.RATIO_BITS)) // (w1 * w2))
    return max(1, (step * ratio + (1 << (cc.RATIO_BITS - 1))) >> cc.RATIO_BITS)


def _level_predictions(codes, depth, b, level_pairs, nodes, mean):
    """Predicted h of each pair of level b from the level-(b+1) means of the nodes beside the
    parent along the split axis: the neighbour's key is the parent's with the axis field ±1."""
    shift = b + 1
    nbits = 3 * depth - shift
    by_key = {codes[s] >> shift: s for s in nodes}
    out = []
    for _, s, _, _ in level_pairs:
        key = codes[s] >> shift
        axis = [(key >> (2 + 3 * t)) & 1 for t in range((nbits + 0) // 3 + 1) if 2 + 3 * t < nbits]
        a = sum(bit << t for t, bit in enumerate(axis))          # the axis coordinate

        def with_axis(v):
            k = key
            for t in range(len(axis)):
                k = (k & ~(1 << (2 + 3 * t))) | (((v >> t) & 1) << (2 + 3 * t))
            return k
        plus = by_key.get(with_axis(a + 1)) if a + 1 < (1 << len(axis)) else None
        minus = by_key.get(with_axis(a - 1)) if a > 0 else None
        row = []
        for ch in range(3):
            c = mean[s][ch]
            if plus is not None and minus is not None:
                row.append(((mean[plus][ch] - mean[minus][ch]) * cc.PRED_BOTH + 4) >> 3)
            elif plus is not None:
                row.append(((mean[plus][ch] - c) * cc.PRED_ONE + 4) >> 3)
            elif minus is not None:
                row.append(((c - mean[minus][ch]) * cc.PRED_ONE + 4) >> 3)
            else:
                row.append(0)
        out.append(row)
    return out


def _coef_context(ch, w, pstate, hp, step, near):
    """(zero-flag, one-flag) model indices of a coefficient."""
    wc = min(w.bit_length() - 1, cc.N_WCLASS - 1)
    pr = 0 if 2 * abs(hp) < step else (1 if abs(hp) < 2 * step else 2)
    if near:
        k = (ch * cc.N_WCLASS + wc) * cc.N_PRSTATE + pr
        return cc.RCTX_NB_ZERO + k, cc.RCTX_NB_ONE + k
    k = ((ch * cc.N_WCLASS + wc) * cc.N_PSTATE + pstate) * cc.N_PRSTATE + pr
    return cc.RCTX_ZERO + k, cc.RCTX_ONE + k


def _raht_walk(codes, depth, pairs, dc, step_y, step_c, skip, nbstate, coef):
    """The top-down process shared by the reference encoder and decoder: for each level, predict,
    then per pair and channel call coef(p, ch, hp, step, ctx, mctx, sctx) → q (q = 0 without a
    call in the levels b < skip[ch]), and reconstruct. ctx is the (zero, one) flag pair; with
    nbstate (method 2) a zero parent and a nonzero previous pair of the level select their own."""
    n = len(codes)
    mean = [[0, 0, 0] for _ in range(n)]
    if n:
        mean[0] = list(dc)
    nodes = [0] if n else []
    parent = {}
    absq = {}
    for b in reversed(range(3 * depth)):
        level = [(i, pr) for i, pr in enumerate(pairs) if pr[0] == b]
        if not level:
            continue
        preds = _level_predictions(codes, depth, b, [pr for _, pr in level], nodes, mean)
        for k, ((p, (_, s, mid, e)), hrow) in enumerate(zip(level, preds)):
            w1, w2, w = mid - s, e - mid, e - s
            pp = parent.get(s)
            prev = absq[level[k - 1][0]] if k > 0 else [0, 0, 0]
            for ch in range(3):
                step = _coef_step(step_y if ch == 0 else step_c, w1, w2)
                hp = hrow[ch]
                pstate = 2 if pp is None else min(absq[pp][ch], 2)
                near = nbstate and pstate == 0 and prev[ch] > 0
                ctx = _coef_context(ch, w, pstate, hp, step, near)
                mctx = (ch * cc.N_WCLASS + min(w.bit_length() - 1, cc.N_WCLASS - 1)) * cc.COEF_UNARY
                sctx = cc.RCTX_SIGN + 3 * ch + (0 if hp < 0 else 1 if hp == 0 else 2)
                q = 0 if b < skip[ch] else coef(p, ch, hp, step, ctx, mctx, sctx)
                absq.setdefault(p, [0, 0, 0])[ch] = abs(q)
                hh = hp + q * step
                m1 = mean[s][ch] - (w2 * hh + w // 2) // w
                mean[s][ch] = min(max(m1, -cc.MEAN_LIMIT), cc.MEAN_LIMIT)
                mean[mid][ch] = min(max(m1 + hh, -cc.MEAN_LIMIT), cc.MEAN_LIMIT)
            parent[s] = parent[mid] = p
        splits = {s: mid for _, s, mid, _ in (pr for _, pr in level)}
        nodes = [x for s in nodes for x in ((s, splits[s]) if s in splits else (s,))]
    return mean


def _encode_coef(enc, model, ctx, mctx, sctx, ch, v):
    enc.bit(model, ctx[0], int(v != 0))
    if v == 0:
        return
    enc.bit(model, sctx, int(v < 0))
    a = abs(v)
    enc.bit(model, ctx[1], int(a > 1))
    if a == 1:
        return
    m = a - 2
    for b in range(cc.COEF_UNARY):
        enc.bit(model, cc.RCTX_MAG + mctx + b, int(m > b))
        if m <= b:
            return
    enc.uint(model, cc.RCTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX, m - cc.COEF_UNARY)


def _decode_coef(dec, model, ctx, mctx, sctx, ch):
    if not dec.bit(model, ctx[0]):
        return 0
    neg = dec.bit(model, sctx)
    if not dec.bit(model, ctx[1]):
        return -1 if neg else 1
    m = 0
    while m < cc.COEF_UNARY and dec.bit(model, cc.RCTX_MAG + mctx + m):
        m += 1
    if m == cc.COEF_UNARY:
        m += dec.uint(model, cc.RCTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX)
    return -(m + 2) if neg else m + 2


def _bit_cost(model, ctx, bit):
    p = model.p1(ctx) / 65536.0
    return -math.log2(p if bit else 1.0 - p)


def _coef_cost(model, ctx, mctx, a):
    """The encoder's estimate of the bits of magnitude a (sign included)."""
    if a == 0:
        return _bit_cost(model, ctx[0], 0)
    bits = _bit_cost(model, ctx[0], 1) + 1.0 + _bit_cost(model, ctx[1],
                                                                       int(a > 1))
    if a > 1:
        m = a - 2
        for b in range(cc.COEF_UNARY):
            bits += _bit_cost(model, cc.RCTX_MAG + mctx + b, int(m > b))
            if m <= b:
                break
        if m >= cc.COEF_UNARY:
            bits += 2.0 * math.log2(m - cc.COEF_UNARY + 1.0) + 1.0
    return bits


def encode_raht(values, codes, depth, step_y, step_c, lam, skip=(0, 0, 0),
                nbstate=False) -> bytes:
    """Range-coded body of the RAHT method for fixed-point values in decode order, with the
    encoder's rate-distortion choice of each level (round to nearest or up to two below); channel
    ch of the levels b < skip[ch] codes nothing; nbstate for method 2's contexts."""
    pairs = raht_pairs(codes, depth)
    h, dc = raht_forward(values, [pr for pr in pairs])
    enc, model = RefEncoder(), RefModel(cc.N_MODEL_RAHT)
    for ch in range(3):
        enc.uint(model, cc.RCTX_DC + ch * 24, 24, 2 * dc[ch] if dc[ch] >= 0 else -2 * dc[ch] - 1)

    def coef(p, ch, hp, step, ctx, mctx, sctx):
        r = h[p][ch] - hp
        nearest = (2 * abs(r) + step) // (2 * step)
        costs = [((abs(r) / step - c) ** 2 + lam * _coef_cost(model, ctx, mctx, c), -c)
                 for c in range(nearest, max(nearest - 3, -1), -1)]
        q = -min(costs)[1]
        q = q if r >= 0 else -q
        _encode_coef(enc, model, ctx, mctx, sctx, ch, q)
        return q
    _raht_walk(codes, depth, pairs, dc, step_y, step_c, skip, nbstate, coef)
    return enc.finish()


def decode_raht(data: bytes, codes, depth, step_y, step_c, skip=(0, 0, 0),
                nbstate=False) -> list[list[int]]:
    """Leaf values (FRAC_BITS fixed point) of a RAHT body; assumes a well-formed stream."""
    dec, model = RefDecoder(data), RefModel(cc.N_MODEL_RAHT)
    dc = []
    for ch in range(3):
        u = dec.uint(model, cc.RCTX_DC + ch * 24, 24)
        dc.append(u >> 1 if u % 2 == 0 else -((u + 1) >> 1))
    pairs = raht_pairs(codes, depth)
    return _raht_walk(codes, depth, pairs, dc, step_y, step_c, skip, nbstate,
                      lambda p, ch, hp, step, ctx, mctx, sctx:
                      _decode_coef(dec, model, ctx, mctx, sctx, ch))

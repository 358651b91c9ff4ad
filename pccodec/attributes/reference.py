"""Plain-Python reference of every colour kernel, written from docs/colour-coding.md for clarity,
not speed. The tests run these and the numba kernels on the same small inputs and compare."""
from __future__ import annotations

import math

from ..entropy.reference import RefDecoder, RefEncoder, RefMixer, RefModel
from . import colour_common as cc
from . import colour_syntax as cs
from . import raht_mixing as mixing
from . import neighbour_search as ns
from . import predictive_common as pc
from . import raht_common as raht
from . import raht_inter as inter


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
    r = ns.SEARCH_RADIUS
    for i, (x, y, z) in enumerate(coords):
        found = []
        for dx in range(-r, r + 1):
            for dy in range(-r, r + 1):
                for dz in range(-r, r + 1):
                    q = where.get((x + dx, y + dy, z + dz))
                    if q is not None:
                        found.append((dx * dx + dy * dy + dz * dz, -q))
        found.sort()
        out.append([(-mq, d2) for d2, mq in found[:ns.K_NEIGHBOURS]])
        where[(x, y, z)] = i
    return out


def _predict(values, nbrs, ch, fallback):
    s = w = 0
    for q, d2 in nbrs:
        wt = int(pc.WEIGHT_BY_D2[d2])
        s += wt * values[q][ch]
        w += wt
    return fallback if w == 0 else (s + w // 2) // w


def _context(absres, nbrs, cross, ch):
    if nbrs:
        act = min((2 * sum(absres[q][ch] for q, _ in nbrs) // len(nbrs)).bit_length(), pc.N_ACT - 1)
    else:
        act = pc.N_ACT - 1
    if ch == 0:
        return act
    return pc.N_CTX_Y + (ch - 1) * pc.N_CTX_C + act * pc.N_CROSS + min(cross.bit_length(),
                                                                       pc.N_CROSS - 1)


def _encode_residual(enc, model, ctx, ch, r):
    enc.bit(model, pc.CTX_ZERO + ctx, int(r != 0))
    if r == 0:
        return
    enc.bit(model, pc.CTX_SIGN + ch, int(r < 0))
    m = abs(r) - 1
    for b in range(pc.UNARY_BINS):
        enc.bit(model, pc.CTX_MAG + ctx * pc.UNARY_BINS + b, int(m > b))
        if m <= b:
            return
    enc.uint(model, pc.CTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX, m - pc.UNARY_BINS)


def _decode_residual(dec, model, ctx, ch):
    if not dec.bit(model, pc.CTX_ZERO + ctx):
        return 0
    neg = dec.bit(model, pc.CTX_SIGN + ch)
    m = 0
    while m < pc.UNARY_BINS and dec.bit(model, pc.CTX_MAG + ctx * pc.UNARY_BINS + m):
        m += 1
    if m == pc.UNARY_BINS:
        m += dec.uint(model, pc.CTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX)
    return -(m + 1) if neg else m + 1


def encode_predictive(values, nbrs, use_nb: bool, default) -> bytes:
    """Range-coded body of the predictive method for values [[Y, Co, Cg], ...] in decode order."""
    enc, model = RefEncoder(), RefModel(pc.N_MODEL_DPCM)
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
    dec, model = RefDecoder(data), RefModel(pc.N_MODEL_DPCM)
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
    ratio = math.isqrt(((w1 + w2) << (2 * raht.RATIO_BITS)) // (w1 * w2))
    return max(1, (step * ratio + (1 << (raht.RATIO_BITS - 1))) >> raht.RATIO_BITS)


def _level_predictions(codes, depth, b, level_pairs, nodes, mean, parent, absq):
    """Per pair of level b: (predicted h, curvature, neighbour state) per channel, from the
    level-(b+1) nodes beside the parent along the split axis (the neighbour's key is the
    parent's with the axis field ±1): the prediction from their means, the curvature
    |m+ + m− − 2m| (0 without both) and the largest |q| (at most 2) of the pairs that made them."""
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
        made = [absq[parent[x]] for x in (plus, minus) if x is not None and x in parent]
        row = []
        for ch in range(3):
            c = mean[s][ch]
            curv = 0
            if plus is not None and minus is not None:
                hp = ((mean[plus][ch] - mean[minus][ch]) * raht.PRED_BOTH + 4) >> 3
                curv = abs(mean[plus][ch] + mean[minus][ch] - 2 * c)
            elif plus is not None:
                hp = ((mean[plus][ch] - c) * raht.PRED_ONE + 4) >> 3
            elif minus is not None:
                hp = ((c - mean[minus][ch]) * raht.PRED_ONE + 4) >> 3
            else:
                hp = 0
            row.append((hp, curv, min(max([q[ch] for q in made], default=0), 2)))
        out.append(row)
    return out


def _coef_context(ch, w, pstate, hp, step, near):
    """(zero-flag, one-flag) model indices of a coefficient."""
    wc = min(w.bit_length() - 1, raht.N_WCLASS - 1)
    pr = 0 if 2 * abs(hp) < step else (1 if abs(hp) < 2 * step else 2)
    if near:
        k = (ch * raht.N_WCLASS + wc) * raht.N_PRSTATE + pr
        return raht.RCTX_NB_ZERO + k, raht.RCTX_NB_ONE + k
    k = ((ch * raht.N_WCLASS + wc) * raht.N_PSTATE + pstate) * raht.N_PRSTATE + pr
    return raht.RCTX_ZERO + k, raht.RCTX_ONE + k


def _edge_class(v, edges):
    return sum(1 for e in edges if v >= e)


def _mix_inputs(ctx, ch, b, curv, nst, pstate, near, prev2, hp, step):
    """Method 3: the model rows of the zero flag (five) and of the one flag (four), and the zero
    flag's weight set (the one flag's is N_MIX_SETS more) (§6.5)."""
    c = int(ch > 0)
    lb = c * mixing.N_LEVEL + b
    kc = _edge_class(8 * curv // step, mixing.CURV_EDGES.tolist())
    kh = _edge_class(8 * abs(hp) // step, mixing.HPC_EDGES.tolist())
    zero = [ctx[0], mixing.RCTX_MIX_A + lb * mixing.N_CURV + kc,
            mixing.RCTX_MIX_B + (lb * 3 + nst) * raht.N_PSTATE + pstate,
            mixing.RCTX_MIX_C + ((c * raht.N_PSTATE + pstate) * 2 + int(near)) * 2 + prev2,
            mixing.RCTX_MIX_D + lb * mixing.N_HPC + kh]
    one = [ctx[1], mixing.RCTX_ONE_A + lb * mixing.N_CURV + kc,
           mixing.RCTX_ONE_B + (lb * 3 + nst) * raht.N_PSTATE + pstate,
           mixing.RCTX_ONE_D + lb * mixing.N_HPC + kh]
    return zero, one, ch * raht.N_PSTATE + pstate


def _raht_walk(codes, depth, pairs, dc, step_y, step_c, skip, nbstate, mixed, coef,
               href=None, weight=None):
    """The top-down process shared by the reference encoder and decoder: for each level, predict,
    then per pair and channel call coef(p, ch, hp, step, ctx, mctx, sctx, mixin) → q (q = 0
    without a call in the levels b < skip[ch]), and reconstruct. ctx is the (zero, one) flag
    pair; with nbstate (methods 2, 3) a zero parent and a nonzero previous pair of the level
    select their own; with `mixed` (method 3) mixin is the flags' (zero rows, one rows, weight
    set), else None. With href (inter RAHT, §6.7: the reference's coefficients per pair)
    weight(ch) → k is called per channel before each level, and blends its predictions."""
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
        preds = _level_predictions(codes, depth, b, [pr for _, pr in level], nodes, mean,
                                   parent, absq)
        if href is not None:
            for ch in range(3):
                k = weight(ch)
                for (p, _), row in zip(level, preds):
                    hp, curv, nst = row[ch]
                    row[ch] = (hp + ((k * (href[p][ch] - hp) + 4) >> 3), curv, nst)
        for k, ((p, (_, s, mid, e)), hrow) in enumerate(zip(level, preds)):
            w1, w2, w = mid - s, e - mid, e - s
            pp = parent.get(s)
            prev = absq[level[k - 1][0]] if k > 0 else [0, 0, 0]
            prev2 = absq[level[k - 2][0]] if k > 1 else [0, 0, 0]
            for ch in range(3):
                step = _coef_step(step_y if ch == 0 else step_c, w1, w2)
                hp, curv, nst = hrow[ch]
                pstate = 2 if pp is None else min(absq[pp][ch], 2)
                near = nbstate and pstate == 0 and prev[ch] > 0
                ctx = _coef_context(ch, w, pstate, hp, step, near)
                mctx = (ch * raht.N_WCLASS + min(w.bit_length() - 1, raht.N_WCLASS - 1)) * raht.COEF_UNARY
                sctx = raht.RCTX_SIGN + 3 * ch + (0 if hp < 0 else 1 if hp == 0 else 2)
                mixin = _mix_inputs(ctx, ch, b, curv, nst, pstate, near, int(prev2[ch] > 0),
                                    hp, step) if mixed else None
                q = 0 if b < skip[ch] else coef(p, ch, hp, step, ctx, mctx, sctx, mixin)
                absq.setdefault(p, [0, 0, 0])[ch] = abs(q)
                hh = hp + q * step
                m1 = mean[s][ch] - (w2 * hh + w // 2) // w
                mean[s][ch] = min(max(m1, -raht.MEAN_LIMIT), raht.MEAN_LIMIT)
                mean[mid][ch] = min(max(m1 + hh, -raht.MEAN_LIMIT), raht.MEAN_LIMIT)
            parent[s] = parent[mid] = p
        splits = {s: mid for _, s, mid, _ in (pr for _, pr in level)}
        nodes = [x for s in nodes for x in ((s, splits[s]) if s in splits else (s,))]
    return mean


class _Flags:
    """Probabilities of a coefficient's zero flag (k = 0) and one flag (k = 1): their method-2
    contexts (methods 1, 2) or the mixtures of method 3."""

    def __init__(self, model: RefModel) -> None:
        self.model = model
        self.mixer = RefMixer(2 * mixing.N_MIX_SETS, mixing.N_MIX_INPUTS)

    def p1(self, k: int, ctx, mixin) -> tuple[int, tuple | None]:
        if mixin is None:
            return self.model.p1(ctx[k]), None
        rows, sel = mixin[k], mixin[2] + k * mixing.N_MIX_SETS
        s = [RefMixer.stretch(self.model.p1(r)) for r in rows] + [256]
        s += [0] * (mixing.N_MIX_INPUTS - len(s))          # the one flag's sets use 5 of 6 weights
        p12 = self.mixer.mix(sel, s)
        return RefMixer.to_p16(p12), (rows, sel, s, p12)

    def learn(self, k: int, ctx, state, bit: int) -> None:
        if state is None:
            self.model.update(ctx[k], bit)
            return
        rows, sel, s, p12 = state
        for r in rows:
            self.model.update(r, bit)
        self.mixer.update(sel, s, p12, bit)


def _encode_tail(enc, model, mctx, ch, a):
    m = a - 2
    for b in range(raht.COEF_UNARY):
        enc.bit(model, raht.RCTX_MAG + mctx + b, int(m > b))
        if m <= b:
            return
    enc.uint(model, raht.RCTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX, m - raht.COEF_UNARY)


def _decode_tail(dec, model, mctx, ch):
    m = 0
    while m < raht.COEF_UNARY and dec.bit(model, raht.RCTX_MAG + mctx + m):
        m += 1
    if m == raht.COEF_UNARY:
        m += dec.uint(model, raht.RCTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX)
    return m + 2


def _bit_cost(model, ctx, bit):
    return _p_cost(model.p1(ctx), bit)


def _p_cost(p16, bit):
    p = p16 / 65536.0
    return -math.log2(p if bit else 1.0 - p)


def _coef_cost(model, pnz, pone, mctx, a):
    """The encoder's estimate of the bits of magnitude a (sign included); pnz and pone are the
    zero and one flags' probabilities of a 1."""
    if a == 0:
        return _p_cost(pnz, 0)
    bits = _p_cost(pnz, 1) + 1.0 + _p_cost(pone, int(a > 1))
    if a > 1:
        m = a - 2
        for b in range(raht.COEF_UNARY):
            bits += _bit_cost(model, raht.RCTX_MAG + mctx + b, int(m > b))
            if m <= b:
                break
        if m >= raht.COEF_UNARY:
            bits += 2.0 * math.log2(m - raht.COEF_UNARY + 1.0) + 1.0
    return bits


def encode_raht(values, codes, depth, step_y, step_c, lam, skip=(0, 0, 0),
                method=cs.METHOD_RAHT, reference=None, weights=None) -> bytes:
    """Range-coded body of RAHT method 1, 2 or 3 for fixed-point values in decode order, with
    the encoder's rate-distortion choice of each level (round to nearest or up to two below);
    channel ch of the levels b < skip[ch] codes nothing. With `reference` (fixed-point values,
    inter RAHT §6.7) weights[b][ch] is the blend weight of level b (the encoder's choice)."""
    pairs = raht_pairs(codes, depth)
    h, dc = raht_forward(values, [pr for pr in pairs])
    enc, model = RefEncoder(), RefModel(inter.N_MODEL_RAHT_INTER)
    flags = _Flags(model)
    for ch in range(3):
        enc.uint(model, raht.RCTX_DC + ch * 24, 24, 2 * dc[ch] if dc[ch] >= 0 else -2 * dc[ch] - 1)

    def coef(p, ch, hp, step, ctx, mctx, sctx, mixin):
        r = h[p][ch] - hp
        pnz, zstate = flags.p1(0, ctx, mixin)
        pone, ostate = flags.p1(1, ctx, mixin)
        nearest = (2 * abs(r) + step) // (2 * step)
        costs = [((abs(r) / step - c) ** 2 + lam * _coef_cost(model, pnz, pone, mctx, c), -c)
                 for c in range(nearest, max(nearest - 3, -1), -1)]
        a = -min(costs)[1]
        enc.bit_p(pnz, int(a > 0))
        flags.learn(0, ctx, zstate, int(a > 0))
        if a:
            enc.bit(model, sctx, int(r < 0))
            enc.bit_p(pone, int(a > 1))
            flags.learn(1, ctx, ostate, int(a > 1))
            if a > 1:
                _encode_tail(enc, model, mctx, ch, a)
        return a if r >= 0 else -a
    href, weight = None, None
    if reference is not None:
        href = raht_forward(reference, pairs)[0]
        levels = iter(sorted({pr[0] for pr in pairs}, reverse=True))
        ks = []

        def weight(ch):
            if ch == 0:
                ks[:] = weights[next(levels)]
            enc.uint(model, inter.RCTX_WEIGHT + ch * inter.WEIGHT_PREFIX_CTX,
                     inter.WEIGHT_PREFIX_CTX, inter.MAX_WEIGHT - ks[ch])
            return ks[ch]
    _raht_walk(codes, depth, pairs, dc, step_y, step_c, skip, method != cs.METHOD_RAHT,
               method == cs.METHOD_RAHT_MIX, coef, href, weight)
    return enc.finish()


def decode_raht(data: bytes, codes, depth, step_y, step_c, skip=(0, 0, 0),
                method=cs.METHOD_RAHT, reference=None) -> list[list[int]]:
    """Leaf values (FRAC_BITS fixed point) of a RAHT body, inter RAHT (§6.7) with the
    `reference` values; assumes a well-formed stream."""
    dec, model = RefDecoder(data), RefModel(inter.N_MODEL_RAHT_INTER)
    flags = _Flags(model)
    dc = []
    for ch in range(3):
        u = dec.uint(model, raht.RCTX_DC + ch * 24, 24)
        dc.append(u >> 1 if u % 2 == 0 else -((u + 1) >> 1))
    pairs = raht_pairs(codes, depth)

    def coef(p, ch, hp, step, ctx, mctx, sctx, mixin):
        pnz, state = flags.p1(0, ctx, mixin)
        nz = dec.bit_p(pnz)
        flags.learn(0, ctx, state, nz)
        if not nz:
            return 0
        neg = dec.bit(model, sctx)
        pone, state = flags.p1(1, ctx, mixin)
        big = dec.bit_p(pone)
        flags.learn(1, ctx, state, big)
        a = _decode_tail(dec, model, mctx, ch) if big else 1
        return -a if neg else a

    def weight(ch):
        return inter.MAX_WEIGHT - dec.uint(model, inter.RCTX_WEIGHT + ch * inter.WEIGHT_PREFIX_CTX,
                                           inter.WEIGHT_PREFIX_CTX)
    href = None if reference is None else raht_forward(reference, pairs)[0]
    return _raht_walk(codes, depth, pairs, dc, step_y, step_c, skip, method != cs.METHOD_RAHT,
                      method == cs.METHOD_RAHT_MIX, coef, href, weight)

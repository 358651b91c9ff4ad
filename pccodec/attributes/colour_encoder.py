"""Colour encoder: voxels in Morton order + RGB → colour payload (docs/colour-coding.md).

qp 0 codes losslessly (neighbour prediction, context-coded residuals); qp > 0 codes a fixed-point
RAHT with quantised coefficients (method 3: the encoder also chooses, by a rate-distortion
search, how many of the finest levels carry no coefficients, and the zero and one flags'
probabilities are mixed from several models). With `reference` colours (a predicted frame) the
encoder also codes against them (lossless: the residual; lossy: inter RAHT, the reference's
coefficients predicting the frame's) and keeps the best mode, signalled in the header: the
smallest lossless, the least rate-distortion cost J lossy.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy import rangecoder as rc
from ..entropy.mixer import to_p16
from ..errors import InputError
from . import colour_common as cc
from . import colour_syntax as cs
from . import raht_mixing as mixing
from . import neighbour_search as ns
from . import predictive_common as pc
from . import raht_common as raht
from . import raht_inter as inter


# Most places one point's three residuals can take in the record (zero, sign, unary, tail).
_POINT_PLACES = 3 * (2 + pc.UNARY_BINS + rc.RECORD_UINT_MAX)


@njit(cache=True, inline="always")
def enc_residual(probs, bits, t, model, ctx, ch, r):
    """Binarise r: zero flag, sign, unary magnitude bins, Exp-Golomb tail (§5), recorded from
    place t (rc.record_bit); returns the next place."""
    if r == 0:
        return rc.record_bit(probs, bits, t, model, pc.CTX_ZERO + ctx, 0)
    t = rc.record_bit(probs, bits, t, model, pc.CTX_ZERO + ctx, 1)
    t = rc.record_bit(probs, bits, t, model, pc.CTX_SIGN + ch, 1 if r < 0 else 0)
    m = (r if r > 0 else -r) - 1
    base = pc.CTX_MAG + ctx * pc.UNARY_BINS
    for b in range(pc.UNARY_BINS):
        more = 1 if m > b else 0
        t = rc.record_bit(probs, bits, t, model, base + b, more)
        if not more:
            return t
    return rc.record_uint(probs, bits, t, model, pc.CTX_EG + ch * cc.EG_PREFIX_CTX,
                          cc.EG_PREFIX_CTX, m - pc.UNARY_BINS)


@njit(cache=True, nogil=True)
def encode_predictive_kernel(sig, nb, nd, use_nb, default, model, st, buf):
    """Code the N×3 values `sig` (Morton order) predictively; returns the bytes needed."""
    n = sig.shape[0]
    absres = np.zeros((n, 3), dtype=np.int32)
    qs = np.empty(nb.shape[1], dtype=np.int64)
    ws = np.empty(nb.shape[1], dtype=np.int64)
    probs = np.empty(rc.RECORD_BLOCK, dtype=np.uint16)
    bits = np.empty(rc.RECORD_BLOCK, dtype=np.uint8)
    t = 0
    for i in range(n):
        if t > rc.RECORD_BLOCK - _POINT_PLACES:
            rc.enc_run(st, buf, probs, bits, t)
            t = 0
        m, wsum = pc.gather_neighbours(nb, nd, i, qs, ws)
        cross = 0
        for ch in range(3):
            if use_nb:
                fb = sig[i - 1, ch] if i > 0 else default[ch]
                pred = pc.predict(sig, qs, ws, m, wsum, ch, fb)
            else:
                pred = 0
            r = sig[i, ch] - pred
            act = pc.activity_class(absres, qs, m, ch)
            t = enc_residual(probs, bits, t, model, pc.residual_context(act, cross, ch), ch, r)
            a = r if r >= 0 else -r
            absres[i, ch] = a
            cross += a
    rc.enc_run(st, buf, probs, bits, t)
    return rc.enc_finish(st, buf)


def _run_coder(kernel, *args) -> bytes:
    """Run an encoding kernel, retrying with a bigger buffer when the first guess was short."""
    n_model = args[-1]
    args = args[:-1]
    size = 64 + 4 * args[0].shape[0] * 3
    while True:
        buf = np.zeros(size, dtype=np.uint8)
        need = kernel(*args, rc.new_model(n_model), rc.new_encoder_state(), buf)
        if need <= size:
            return bytes(buf[:need])
        size = int(need)


def _encode_predictive(sig: np.ndarray, nb: np.ndarray, nd: np.ndarray, ref_mode: int) -> bytes:
    default = np.array([0, 0, 0] if ref_mode != cs.REF_NONE else [128, 0, 0], dtype=np.int64)
    use_nb = ref_mode != cs.REF_DIRECT
    return _run_coder(encode_predictive_kernel, sig, nb, nd, use_nb, default, pc.N_MODEL_DPCM)


@njit(cache=True, inline="always")
def enc_coef_tail(probs, bits, t, model, mctx, ch, a):
    """Binarise a magnitude a ≥ 2 after its one flag: unary bins, Exp-Golomb (§6.4), recorded
    from place t; returns the next place."""
    m = a - 2
    for b in range(raht.COEF_UNARY):
        more = 1 if m > b else 0
        t = rc.record_bit(probs, bits, t, model, raht.RCTX_MAG + mctx + b, more)
        if not more:
            return t
    return rc.record_uint(probs, bits, t, model, raht.RCTX_EG + ch * cc.EG_PREFIX_CTX,
                          cc.EG_PREFIX_CTX, m - raht.COEF_UNARY)


# Most places one pair's three coefficients can take in the record (zero, sign, one, tail).
_PAIR_PLACES = 3 * (3 + raht.COEF_UNARY + rc.RECORD_UINT_MAX)


@njit(cache=True, inline="always")
def _bit_cost(model, ctx, bit):
    return _p_cost(rc.model_p1(model, ctx), bit)


@njit(cache=True, inline="always")
def _p_cost(p16, bit):
    p = p16 / 65536.0
    return -np.log2(p if bit else 1.0 - p)


@njit(cache=True, nogil=True)
def _coef_cost(model, pnz, pone, mctx, a):
    """Estimated bits of coding magnitude a (> 0 includes the sign) with the current model; pnz
    and pone are the zero and one flags' probabilities of a 1."""
    if a == 0:
        return _p_cost(pnz, 0)
    bits = _p_cost(pnz, 1) + 1.0 + _p_cost(pone, 1 if a > 1 else 0)
    if a > 1:
        m = a - 2
        for b in range(raht.COEF_UNARY):
            bits += _bit_cost(model, raht.RCTX_MAG + mctx + b, 1 if m > b else 0)
            if m <= b:
                break
        if m >= raht.COEF_UNARY:
            bits += 2.0 * np.log2(m - raht.COEF_UNARY + 1.0) + 1.0
    return bits


@njit(cache=True, nogil=True)
def choose_weight(h, href, hpred, ps, pe, ch, cstep, coded):
    """The encoder's inter weight (§6.7) of channel ch of a level: the k in 0..8 of least
    estimated cost over the level's pairs, x = |h − blended prediction| / step each: coded,
    log2(1 + x²) (about the bits of a large residual, the distortion of a small one); skipped,
    x² (distortion alone)."""
    j = np.zeros(inter.MAX_WEIGHT + 1)
    for p in range(ps, pe):
        hi = hpred[p - ps, ch]
        d = href[p, ch] - hi
        r = h[p, ch] - hi
        inv = 1.0 / cstep[p - ps]
        for k in range(inter.MAX_WEIGHT + 1):
            x = (r - ((k * d + (inter.MAX_WEIGHT >> 1)) >> inter.WEIGHT_SHIFT)) * inv
            j[k] += np.log2(1.0 + x * x) if coded else x * x
    return np.argmin(j)


@njit(cache=True, nogil=True)
def encode_raht_kernel(h, dc, codes, pairs, level_start, step_y, step_c, skip, nbstate, mixmode,
                       lam, href, model, weights, st, buf):
    """Top-down, as the decoder: predict each level from decoded means, quantise the residual
    h − prediction, code q, reconstruct; channel ch of levels b < skip[ch] codes nothing,
    nbstate (methods 2, 3) enables the previous-pair contexts and mixmode (method 3) mixes the
    zero and one flags' probabilities with `weights`.
    A non-empty `href` (inter RAHT, §6.7) blends each level's prediction towards the
    reference's coefficients by a weight the encoder chooses (choose_weight) and codes first.
    Returns (bytes needed, the decoder's leaf values, the weights: levels × 3, 0 unless inter).

    The quantiser picks, among round-to-nearest and the two levels below it, the q with least
    (r/step − q)² + lam · bits, the bits estimated from the live context model (a rate-distortion
    quantiser: the distortion is in step² units, which weigh every coefficient alike, as RAHT is
    orthonormal once each coefficient is scaled by its step)."""
    n = codes.shape[0]
    levels = level_start.shape[0] - 1
    for ch in range(3):
        rc.enc_uint(st, buf, model, raht.RCTX_DC + ch * 24, 24, rc.zigzag(dc[ch]))
    mean = np.zeros((n, 3), dtype=np.int64)
    if n > 0:
        mean[0, :] = dc
    par, aq, nodes, ncodes, tmp, hpred, hcurv, hnst, m = raht.raht_buffers(codes, pairs, mixmode)
    zc = np.zeros(mixing.N_MIX_ZERO, dtype=np.int64)
    oc = np.zeros(mixing.N_MIX_ONE, dtype=np.int64)
    zs = np.zeros(mixing.N_MIX_ZERO + 1, dtype=np.int64)
    os_ = np.zeros(mixing.N_MIX_ONE + 1, dtype=np.int64)
    probs = np.empty(rc.RECORD_BLOCK, dtype=np.uint16)
    bits = np.empty(rc.RECORD_BLOCK, dtype=np.uint8)
    chosen = np.zeros((levels, 3), dtype=np.int64)
    cstep = np.zeros(n if href.shape[0] > 0 else 0, dtype=np.float64)
    t = 0
    for b in range(levels - 1, -1, -1):
        ps = level_start[b]
        pe = level_start[b + 1]
        if ps == pe:
            continue
        raht.raht_level_predict(codes, nodes, ncodes, m, b, levels, pairs, ps, pe, mean, hpred,
                              par, aq, hcurv, hnst, mixmode)
        if href.shape[0] > 0:
            if t > rc.RECORD_BLOCK - 3 * rc.RECORD_UINT_MAX:
                rc.enc_run(st, buf, probs, bits, t)
                t = 0
            for ch in range(3):
                stp = step_y if ch == 0 else step_c
                for p in range(ps, pe):
                    cstep[p - ps] = raht.coef_step(stp, raht.step_ratio(pairs[p, 1] - pairs[p, 0],
                                                                        pairs[p, 2] - pairs[p, 1]))
                k = choose_weight(h, href, hpred, ps, pe, ch, cstep, b >= skip[ch])
                chosen[b, ch] = k
                t = rc.record_uint(probs, bits, t, model, inter.weight_context(ch),
                                   inter.WEIGHT_PREFIX_CTX, inter.MAX_WEIGHT - k)
                inter.blend_level(hpred, href, ps, pe, ch, k)
        for p in range(ps, pe):
            if t > rc.RECORD_BLOCK - _PAIR_PLACES:
                rc.enc_run(st, buf, probs, bits, t)
                t = 0
            s, mid, e = pairs[p, 0], pairs[p, 1], pairs[p, 2]
            w1 = mid - s
            w2 = e - mid
            ratio = raht.step_ratio(w1, w2)
            pp = par[s]
            for ch in range(3):
                stp = raht.coef_step(step_y if ch == 0 else step_c, ratio)
                hp = hpred[p - ps, ch]
                if b < skip[ch]:
                    aq[p, ch] = 0
                    raht.raht_synthesis(mean, s, mid, w1, w2, ch, hp)
                    continue
                r = h[p, ch] - hp
                a = r if r >= 0 else -r
                ctx, sel = mixing.coef_contexts(nbstate, mixmode, pp, p, ps, aq, ch, e - s, b, hp,
                                            stp, hcurv, hnst, zc, oc)
                mctx = raht.mag_context(ch, e - s)
                pz12 = 0
                po12 = 0
                if mixmode:
                    pz12 = mixing.mix_predict(model, weights, zc, mixing.N_MIX_ZERO, sel, zs)
                    po12 = mixing.mix_predict(model, weights, oc, mixing.N_MIX_ONE, sel + mixing.N_MIX_SETS,
                                          os_)
                    pnz = to_p16(pz12)
                    pone = to_p16(po12)
                else:
                    pnz = rc.model_p1(model, raht.zero_ctx(ctx))
                    pone = rc.model_p1(model, raht.one_ctx(ctx))
                x = a / stp
                v = (2 * a + stp) // (2 * stp)
                best = v
                bestj = 1e300
                for cand in range(v, v - 3, -1):
                    if cand < 0:
                        break
                    j = (x - cand) ** 2 + lam * _coef_cost(model, pnz, pone, mctx, cand)
                    if j < bestj:
                        bestj = j
                        best = cand
                v = best
                nz = 1 if v else 0
                t = rc.record_bit_p(probs, bits, t, pnz, nz)
                if mixmode:
                    mixing.mix_learn(model, weights, zc, mixing.N_MIX_ZERO, sel, zs, pz12, nz)
                else:
                    rc.model_update(model, raht.zero_ctx(ctx), nz)
                if nz:
                    t = rc.record_bit(probs, bits, t, model, raht.sign_context(ch, hp),
                                      1 if r < 0 else 0)
                    big = 1 if v > 1 else 0
                    t = rc.record_bit_p(probs, bits, t, pone, big)
                    if mixmode:
                        mixing.mix_learn(model, weights, oc, mixing.N_MIX_ONE, sel + mixing.N_MIX_SETS, os_,
                                     po12, big)
                    else:
                        rc.model_update(model, raht.one_ctx(ctx), big)
                    if big:
                        t = enc_coef_tail(probs, bits, t, model, mctx, ch, v)
                aq[p, ch] = v
                raht.raht_synthesis(mean, s, mid, w1, w2, ch, hp + (v if r >= 0 else -v) * stp)
            par[s] = p
            par[mid] = p
        m = raht.raht_split_nodes(codes, nodes, ncodes, m, pairs, ps, pe, tmp)
    rc.enc_run(st, buf, probs, bits, t)
    return rc.enc_finish(st, buf), mean, chosen


# Chroma qp = luma qp + 6 by default, rising to + 12 from luma qp 40 on: the loot chroma is
# smooth (it went through JPEG's chroma subsampling) and its PSNR stays 8-10 dB above luma's at
# low rates, where chroma bytes are then better spent on luma (docs/colour-coding.md, "Results").
DEFAULT_CHROMA_QP_OFFSET = 6
MAX_CHROMA_QP_OFFSET = 12


def default_chroma_qp_offset(qp: int) -> int:
    """The encoder's chroma qp offset for luma qp `qp` (6 up to qp 28, one more per 2 qp, 12
    from qp 40)."""
    return min(MAX_CHROMA_QP_OFFSET, DEFAULT_CHROMA_QP_OFFSET + max(0, (qp - 28) // 2))


# A predicted frame's colour modes (lossless: intra, reference, reference + neighbours; lossy:
# intra, inter RAHT) are screened
# before one is coded in full, and only those within 3 % of the best are. Lossless each is
# coded on the first 1/16 of the points in decode order (on loot intra won by 19-27 % in every
# frame measured, with or without a tolerance, on the prefix as in full); lossy by J at the
# skip search's first point, over all points (on a prefix the wrong mode won at qp 40:
# coarse levels, which a prefix does not have, dominate at low rates).
SCREEN_FRACTION = 16
SCREEN_MIN_POINTS = 4096
SCREEN_MARGIN = 0.03
RDO_LAMBDA = 0.1                  # bits → step² units in the quantiser's choice (measured)


def _encode_raht(sig: np.ndarray, codes: np.ndarray, pairs: np.ndarray, level_start: np.ndarray,
                 step_y: int, step_c: int, skip: np.ndarray, method: int = cs.METHOD_RAHT_MIX,
                 href: np.ndarray | None = None) -> tuple[bytes, np.ndarray]:
    """(body, decoded leaf values) of RAHT method 1, 2 or 3 with the given
    skipped levels (all zero for method 1); with `href`, the reference's coefficients, inter
    RAHT (§6.7, method 3 only)."""
    h, dc = raht.raht_forward(np.ascontiguousarray(sig, dtype=np.int64), pairs)
    size = 64 + 4 * sig.shape[0] * 3
    while True:
        buf = np.zeros(size, dtype=np.uint8)
        need, mean, _ = encode_raht_kernel(
            h, dc, codes, pairs, level_start, step_y, step_c, skip, method != cs.METHOD_RAHT,
            method == cs.METHOD_RAHT_MIX, RDO_LAMBDA,
            inter.no_reference() if href is None else href,
            rc.new_model(inter.N_MODEL_RAHT_INTER), mixing.raht_mixer(), rc.new_encoder_state(),
            buf)
        if need <= size:
            return bytes(buf[:need]), mean
        size = int(need)


def _skip_start(qp: int) -> int:
    """Where the search for skipped luma levels starts: measured optima on the loot frames
    (about one binary level per 2 qp above 30)."""
    return max(0, (qp - 30) // 2)


class _SkipSearch:
    """The encoder's choice of skipped levels: least J = SSE_Y/step_y² + SSE_C/step_c² +
    λ·bits (the per-coefficient quantiser's trade-off), by local descent over the luma count,
    then the chroma count. `start()` is the size at the descent's first point (a screening
    cost), `run()` the descent: (skip_y, skip_c, body).

    Without a hint the luma descent starts at _skip_start(qp) with chroma six levels deeper,
    and the chroma descent at luma + 6. `hint` (the previous frame's choice) is the first point
    of both descents, with chroma held at the hint's while luma moves: consecutive frames'
    optima are close (at qp 16 a descent from chroma = luma + 6 took 9 trial codings where 3
    reach the same choice). `search=False` (with a hint) takes the hint as it is: one coding."""

    def __init__(self, sig: np.ndarray, codes: np.ndarray, pairs: np.ndarray,
                 level_start: np.ndarray, step_y: int, step_c: int, qp: int, depth: int,
                 hint: tuple[int, int] | None = None, search: bool = True,
                 href: np.ndarray | None = None):
        self.sig = np.ascontiguousarray(sig, dtype=np.int64)
        self.href = href
        self.args = (codes, pairs, level_start, step_y, step_c)
        self.w = np.array([1.0 / step_y ** 2, 1.0 / step_c ** 2, 1.0 / step_c ** 2])
        self.top = 3 * depth
        if hint is None:
            first = min(_skip_start(qp), self.top)
            self.first = (first, min(first + 6, self.top))
        else:
            self.first = (min(hint[0], self.top), min(hint[1], self.top))
        self.hinted = hint is not None
        self.search = search or hint is None
        self.memo: dict[tuple[int, int], tuple[float, bytes]] = {}

    def cost(self, sy: int, sc: int) -> float:
        if (sy, sc) not in self.memo:
            body, mean = _encode_raht(self.sig, *self.args, cs.skip_array(sy, sc),
                                      href=self.href)
            d = (((mean - self.sig).astype(np.float64) ** 2).sum(axis=0) * self.w).sum()
            self.memo[sy, sc] = (d + RDO_LAMBDA * 8 * len(body), body)
        return self.memo[sy, sc][0]

    def start(self) -> float:
        """J at the descent's first point (the modes are finally compared by J)."""
        return self.cost(*self.first)

    def run(self) -> tuple[int, int, bytes]:
        def descend(at: int, f) -> int:
            for step in (1, -1):
                while 0 <= at + step <= self.top and f(at + step) < f(at):
                    at += step
            return at

        sy, sc = self.first
        if self.search and self.hinted:
            sy = descend(sy, lambda k: self.cost(k, self.first[1]))
        elif self.search:
            sy = descend(sy, lambda k: self.cost(k, min(k + 6, self.top)))
            sc = min(sy + 6, self.top)
        if self.search:
            sc = descend(sc, lambda k: self.cost(sy, k))
        self.cost(sy, sc)
        return sy, sc, self.memo[sy, sc][1]


def merge_duplicate_colours(voxels: np.ndarray,
                            colours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge points that share a voxel: one voxel each, with the rounded mean of their colours.

    Returns (unique voxels in lexicographic order, N×3 uint8 colours); the mean rounds half up.
    """
    v = np.asarray(voxels, dtype=np.int64)
    c = np.asarray(colours)
    uniq, inv, counts = np.unique(v, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    sums = np.zeros((uniq.shape[0], 3), dtype=np.int64)
    np.add.at(sums, inv, c.astype(np.int64))
    merged = (sums + counts[:, None] // 2) // counts[:, None]
    return uniq, merged.astype(np.uint8)


def _check_colours(colours: np.ndarray, n: int, what: str) -> np.ndarray:
    c = np.asarray(colours)
    if c.shape != (n, 3):
        raise InputError(f"colour: {what} must be {n}×3, got shape {c.shape}")
    if c.dtype != np.uint8:
        if not np.issubdtype(c.dtype, np.integer) or (c.size and (c.min() < 0 or c.max() > 255)):
            raise InputError(f"colour: {what} must be uint8 RGB, got {c.dtype}")
        c = c.astype(np.uint8)
    return c


def payload_method(qp: int) -> int:
    """The colour method encode_colours writes at this qp (what the stream's version must allow)."""
    return cs.METHOD_PREDICTIVE if qp == 0 else cs.METHOD_RAHT_MIX


def encode_colours(voxels: np.ndarray, colours: np.ndarray, depth: int, qp: int = 0,
                   reference: np.ndarray | None = None,
                   chroma_qp_offset: int | None = None,
                   skip_hint: tuple[int, int] | None = None,
                   skip_search: bool = True, inter_raht: bool = True) -> bytes:
    """Colour payload for N voxels (N×3 int, any order) with N×3 uint8 RGB colours.

    qp 0 is lossless; 1..63 is lossy (the step doubles every 6 qp, §6). `reference`, N×3 uint8, is
    the colour the decoder will already have for each voxel (a predicted frame); the encoder then
    keeps the cheapest of intra and reference-based coding. `chroma_qp_offset` moves the chroma
    qp of the lossy method (clamped to 1..63; default: `default_chroma_qp_offset(qp)`).
    `skip_hint`, lossy only: the (luma, chroma) skipped levels of the previous frame, where the
    search for this frame's starts; with `skip_search=False` they are used as they are (one
    trial coding per mode instead of three or more). `inter_raht`, lossy with a reference:
    also try inter RAHT (ref_mode 3, stream version 1.7; False for older streams).
    """
    v = cc.check_voxels(voxels, depth)
    n = v.shape[0]
    c = _check_colours(colours, n, "colours")
    if not isinstance(qp, (int, np.integer)) or not 0 <= qp <= cs.MAX_QP:
        raise InputError(f"colour: qp must be 0..{cs.MAX_QP}, got {qp!r}")
    ref = None if reference is None else _check_colours(reference, n, "reference")
    order, codes = cc.decode_order(v, depth)
    candidates = []
    if qp == 0:
        ycc = pc.rgb_to_ycocg(cc.in_decode_order(c, order))
        ref_ycc = None if ref is None else pc.rgb_to_ycocg(cc.in_decode_order(ref, order))
        vd = cc.in_decode_order(v, order)
        nb, nd = ns.find_neighbours(vd, codes, depth)
        modes = [cs.REF_NONE] if ref is None else [cs.REF_NONE, cs.REF_DIRECT, cs.REF_DPCM]
        sigs = {m: np.ascontiguousarray(ycc if m == cs.REF_NONE else ycc - ref_ycc)
                for m in modes}
        k = n // SCREEN_FRACTION
        if len(modes) > 1 and k >= SCREEN_MIN_POINTS:
            nbk, ndk = ns.find_neighbours(vd[:k], codes[:k], depth)
            modes = _screened({m: len(_encode_predictive(sigs[m][:k], nbk, ndk, m))
                               for m in modes})
        for mode in modes:
            body = _encode_predictive(sigs[mode], nb, nd, mode)
            candidates.append(cs.write_header(payload_method(qp), 0, 0, mode, n) + body)
    else:
        if chroma_qp_offset is None:
            chroma_qp_offset = default_chroma_qp_offset(qp)
        qp_c = min(qp + chroma_qp_offset, cs.MAX_QP) if qp + chroma_qp_offset > 0 else 1
        pairs, level_start = raht.raht_pairs(codes, depth)
        yuv = raht.rgb_to_yuv_fixed(cc.in_decode_order(c, order))
        # Inter RAHT replaces the residual against the reference: its weight 8 is about that
        # residual, and it had the smaller J in each of loot frames 2-6 at qp 34 (the residual
        # decoded 0.5-1.2 dB worse, docs/colour-coding.md §8 "Predicted frames").
        modes = [cs.REF_NONE] if ref is None else [cs.REF_NONE,
                                                   cs.REF_INTER if inter_raht else cs.REF_DIRECT]
        href = ref_yuv = None
        if ref is not None:
            ref_yuv = raht.rgb_to_yuv_fixed(cc.in_decode_order(ref, order))
            if inter_raht:
                href = raht.raht_forward(ref_yuv, pairs)[0]
        searches = {m: _SkipSearch(yuv - ref_yuv if m == cs.REF_DIRECT else yuv, codes, pairs,
                                   level_start, raht.qp_step(qp), raht.qp_step(qp_c), qp, depth,
                                   skip_hint, skip_search, href if m == cs.REF_INTER else None)
                    for m in modes}
        if len(modes) > 1 and n >= SCREEN_MIN_POINTS:
            modes = _screened({m: searches[m].start() for m in modes})
        costs = []
        for mode in modes:
            sy, sc, body = searches[mode].run()
            costs.append(searches[mode].cost(sy, sc))
            candidates.append(cs.write_header(payload_method(qp), qp, qp_c, mode, n)
                              + bytes([sy, sc]) + body)
        # Lossy modes differ in distortion too (a residual against the reference decodes
        # worse than intra coding at the same qp): keep the least J, not the fewest bytes.
        return candidates[int(np.argmin(costs))]
    return min(candidates, key=len)


def _screened(costs: dict[int, float]) -> list[int]:
    """The candidate modes worth coding in full: those whose screening cost is within
    SCREEN_MARGIN of the best (in their original order)."""
    best = min(costs.values())
    return [m for m, c in costs.items() if c <= best * (1 + SCREEN_MARGIN)]

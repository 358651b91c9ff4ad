"""Colour decoder: voxels in Morton order + colour payload → RGB (docs/colour-coding.md).

Imports only the shared rules and the range decoder: nothing from the encoder side.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..bitstream import ids
from ..entropy import rangecoder as rc
from ..entropy.mixer import to_p16
from ..entropy.model_common import OVERRUN_SLACK
from ..errors import CorruptStreamError
from . import colour_common as cc
from . import colour_syntax as cs
from . import raht_mixing as mixing
from . import neighbour_search as ns
from . import predictive_common as pc
from . import raht_common as raht
from . import raht_inter as inter


@njit(cache=True, inline="always")
def dec_residual(st, data, model, ctx, ch, code, rng, pos, end, over):
    """Inverse of the encoder's binarisation (§5); a value beyond VALUE_LIMIT marks an error.
    The range decoder's state travels in (code, rng, pos, end, over), kept in registers by the
    caller; st is only used for the rare Exp-Golomb escape. Returns (value, code, rng, pos,
    over)."""
    bit, code, rng, pos, over = rc.dec_bit_ctx_local(data, code, rng, pos, end, over, model,
                                                     pc.CTX_ZERO + ctx)
    if not bit:
        return 0, code, rng, pos, over
    neg, code, rng, pos, over = rc.dec_bit_ctx_local(data, code, rng, pos, end, over, model,
                                                     pc.CTX_SIGN + ch)
    base = pc.CTX_MAG + ctx * pc.UNARY_BINS
    m = 0
    while m < pc.UNARY_BINS:
        bit, code, rng, pos, over = rc.dec_bit_ctx_local(data, code, rng, pos, end, over, model,
                                                         base + m)
        if not bit:
            break
        m += 1
    if m == pc.UNARY_BINS:
        rc.dec_state_store(st, code, rng, pos, over)
        t = rc.dec_uint(st, data, model, pc.CTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX,
                        pc.MAX_RESIDUAL_BITS)
        code, rng, pos, end, over = rc.dec_state_load(st)
        if t < 0:
            return 4 * pc.VALUE_LIMIT, code, rng, pos, over
        m += t
    return (-(m + 1) if neg else m + 1), code, rng, pos, over


@njit(cache=True, nogil=True)
def decode_predictive_kernel(data, start, nb, nd, use_nb, default, model):
    """Decode N×3 values in Morton order; returns (values, overrun, ok)."""
    n = nb.shape[0]
    st = rc.dec_init(data, start, data.shape[0])
    code, rng, pos, end, over = rc.dec_state_load(st)
    sig = np.zeros((n, 3), dtype=np.int32)
    absres = np.zeros((n, 3), dtype=np.int32)
    qs = np.empty(nb.shape[1], dtype=np.int64)
    ws = np.empty(nb.shape[1], dtype=np.int64)
    for i in range(n):
        m, wsum = pc.gather_neighbours(nb, nd, i, qs, ws)
        cross = 0
        for ch in range(3):
            if use_nb:
                fb = sig[i - 1, ch] if i > 0 else default[ch]
                pred = pc.predict(sig, qs, ws, m, wsum, ch, fb)
            else:
                pred = 0
            act = pc.activity_class(absres, qs, m, ch)
            r, code, rng, pos, over = dec_residual(st, data, model,
                                                   pc.residual_context(act, cross, ch), ch,
                                                   code, rng, pos, end, over)
            v = pred + r
            if v < -pc.VALUE_LIMIT or v > pc.VALUE_LIMIT:
                return sig, over, False
            sig[i, ch] = v
            a = r if r >= 0 else -r
            absres[i, ch] = a
            cross += a
    return sig, over, True


@njit(cache=True, inline="always")
def dec_coef_tail(st, data, model, mctx, ch):
    """Inverse of the encoder's binarisation of a magnitude ≥ 2 after its one flag (§6.4);
    -1 << 40 marks corruption."""
    m = 0
    while m < raht.COEF_UNARY and rc.dec_bit(st, data, model, raht.RCTX_MAG + mctx + m):
        m += 1
    if m == raht.COEF_UNARY:
        t = rc.dec_uint(st, data, model, raht.RCTX_EG + ch * cc.EG_PREFIX_CTX, cc.EG_PREFIX_CTX,
                        raht.MAX_COEF_BITS)
        if t < 0:
            return np.int64(-1) << 40
        m += t
    return np.int64(m + 2)


@njit(cache=True, nogil=True)
def decode_raht_kernel(data, start, codes, pairs, level_start, step_y, step_c, skip, nbstate,
                       mixmode, model, weights, href):
    """Decode DC and coefficients top-down (level by level, Morton order within a level) and
    synthesise the leaf values as they come. Channel ch of levels b < skip[ch] carries no
    coefficient: its difference is the prediction alone; nbstate (methods 2, 3) enables the
    previous-pair contexts and mixmode (method 3) mixes the zero and one flags' probabilities
    with `weights`. A non-empty `href` (inter RAHT, §6.7: the reference's coefficients per
    pair) blends each level's prediction towards it by a weight decoded before the level.

    Returns (values N×3 int64 with FRAC_BITS fraction bits, overrun, ok).
    """
    n = codes.shape[0]
    levels = level_start.shape[0] - 1
    st = rc.dec_init(data, start, data.shape[0])
    mean = np.zeros((n, 3), dtype=np.int64)
    for ch in range(3):
        u = rc.dec_uint(st, data, model, raht.RCTX_DC + ch * 24, 24, 40)
        if u < 0:
            return mean, st[4], False
        d = rc.unzigzag(u)
        if d < -raht.MEAN_LIMIT or d > raht.MEAN_LIMIT:
            return mean, st[4], False
        if n > 0:
            mean[0, ch] = d
    par, aq, nodes, ncodes, tmp, hpred, hcurv, hnst, m = raht.raht_buffers(codes, pairs, mixmode)
    zc = np.zeros(mixing.N_MIX_ZERO, dtype=np.int64)
    oc = np.zeros(mixing.N_MIX_ONE, dtype=np.int64)
    zs = np.zeros(mixing.N_MIX_ZERO + 1, dtype=np.int64)
    os_ = np.zeros(mixing.N_MIX_ONE + 1, dtype=np.int64)
    for b in range(levels - 1, -1, -1):
        ps = level_start[b]
        pe = level_start[b + 1]
        if ps == pe:
            continue
        raht.raht_level_predict(codes, nodes, ncodes, m, b, levels, pairs, ps, pe, mean, hpred,
                              par, aq, hcurv, hnst, mixmode)
        if href.shape[0] > 0:
            for ch in range(3):
                d = rc.dec_uint(st, data, model, inter.weight_context(ch),
                                inter.WEIGHT_PREFIX_CTX, inter.WEIGHT_MAX_BITS)
                if d < 0 or d > inter.MAX_WEIGHT:
                    return mean, st[4], False
                inter.blend_level(hpred, href, ps, pe, ch, inter.MAX_WEIGHT - d)
        for p in range(ps, pe):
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
                ctx, sel = mixing.coef_contexts(nbstate, mixmode, pp, p, ps, aq, ch, e - s, b, hp,
                                            stp, hcurv, hnst, zc, oc)
                if mixmode:
                    p12 = mixing.mix_predict(model, weights, zc, mixing.N_MIX_ZERO, sel, zs)
                    nz = rc.dec_bit_p(st, data, to_p16(p12))
                    mixing.mix_learn(model, weights, zc, mixing.N_MIX_ZERO, sel, zs, p12, nz)
                else:
                    nz = rc.dec_bit(st, data, model, raht.zero_ctx(ctx))
                v = np.int64(0)
                if nz:
                    neg = rc.dec_bit(st, data, model, raht.sign_context(ch, hp))
                    if mixmode:
                        p12 = mixing.mix_predict(model, weights, oc, mixing.N_MIX_ONE,
                                             sel + mixing.N_MIX_SETS, os_)
                        big = rc.dec_bit_p(st, data, to_p16(p12))
                        mixing.mix_learn(model, weights, oc, mixing.N_MIX_ONE, sel + mixing.N_MIX_SETS, os_,
                                     p12, big)
                    else:
                        big = rc.dec_bit(st, data, model, raht.one_ctx(ctx))
                    v = dec_coef_tail(st, data, model, raht.mag_context(ch, e - s), ch) if big \
                        else np.int64(1)
                    if neg:
                        v = -v
                a = v if v >= 0 else -v
                dq = v * stp
                if a > raht.COEF_LIMIT or dq < -raht.COEF_LIMIT or dq > raht.COEF_LIMIT:
                    return mean, st[4], False
                aq[p, ch] = a
                raht.raht_synthesis(mean, s, mid, w1, w2, ch, hp + dq)
            par[s] = p
            par[mid] = p
        m = raht.raht_split_nodes(codes, nodes, ncodes, m, pairs, ps, pe, tmp)
    return mean, st[4], True


@njit(cache=True, nogil=True)
def ycocg_to_rgb8(ycc):
    """Inverse YCoCg-R (§3) to uint8; ok is False when a channel leaves 0..255."""
    n = ycc.shape[0]
    out = np.empty((n, 3), dtype=np.uint8)
    for i in range(n):
        r, g, b = pc.ycocg_inverse(ycc[i, 0], ycc[i, 1], ycc[i, 2])
        if r < 0 or r > 255 or g < 0 or g > 255 or b < 0 or b > 255:
            return out, False
        out[i, 0] = r
        out[i, 1] = g
        out[i, 2] = b
    return out, True


def decode_colours(voxels: np.ndarray, payload: bytes, depth: int,
                   reference: np.ndarray | None = None,
                   minor: int = ids.VERSION_MINOR) -> np.ndarray:
    """N×3 uint8 RGB for `voxels` (the same N×3 voxels, in the same order, as were encoded);
    `minor` is the stream's minor version, which decides the legal methods."""
    v = cc.check_voxels(voxels, depth)
    n = v.shape[0]
    payload = bytes(payload)
    method, qp, qp_chroma, ref_mode = cs.read_header(payload, n, minor)
    if ref_mode != cs.REF_NONE:
        if reference is None:
            raise CorruptStreamError("colour payload codes against reference colours, but the "
                                     "frame has none", chunk="COLR", offset=4)
        ref = np.asarray(reference)
        if ref.shape != (n, 3) or ref.dtype != np.uint8:
            raise CorruptStreamError(f"reference colours must be {n}×3 uint8, got {ref.shape} "
                                     f"{ref.dtype}", chunk="COLR")
    order, codes = cc.decode_order(v, depth)
    data = np.frombuffer(payload, dtype=np.uint8)
    if method == cs.METHOD_PREDICTIVE:
        nb, nd = ns.find_neighbours(cc.in_decode_order(v, order), codes, depth)
        default = np.array([0, 0, 0] if ref_mode != cs.REF_NONE else [128, 0, 0], dtype=np.int64)
        sig, overrun, ok = decode_predictive_kernel(data, cs.HEADER_SIZE, nb, nd,
                                                    ref_mode != cs.REF_DIRECT, default,
                                                    rc.new_model(pc.N_MODEL_DPCM))
    else:
        skip = cs.skip_array(*cs.read_skip_levels(payload, method, depth))
        pairs, level_start = raht.raht_pairs(codes, depth)
        href = inter.no_reference()
        if ref_mode == cs.REF_INTER:
            href, _ = raht.raht_forward(raht.rgb_to_yuv_fixed(cc.in_decode_order(ref, order)),
                                        pairs)
        sig, overrun, ok = decode_raht_kernel(data, cs.body_start(method), codes, pairs,
                                              level_start, raht.qp_step(qp), raht.qp_step(qp_chroma),
                                              skip, method != cs.METHOD_RAHT,
                                              method == cs.METHOD_RAHT_MIX,
                                              rc.new_model(inter.N_MODEL_RAHT_INTER),
                                              mixing.raht_mixer(), href)
    if not ok:
        raise CorruptStreamError("colour value out of range", chunk="COLR")
    if overrun > OVERRUN_SLACK:
        raise CorruptStreamError(f"colour payload ends {overrun} bytes early", chunk="COLR",
                                 offset=len(payload))
    if method == cs.METHOD_PREDICTIVE:
        if ref_mode != cs.REF_NONE:
            sig = sig + pc.rgb_to_ycocg(cc.in_decode_order(ref, order))
        rgb, ok = ycocg_to_rgb8(sig)
        if not ok:
            raise CorruptStreamError("lossless colour decodes outside 0..255", chunk="COLR")
    else:
        if ref_mode == cs.REF_DIRECT:
            sig = sig + raht.rgb_to_yuv_fixed(cc.in_decode_order(ref, order))
        rgb = raht.yuv_fixed_to_rgb(sig)
    return cc.from_decode_order(rgb, order)

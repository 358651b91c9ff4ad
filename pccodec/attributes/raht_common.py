"""Rules of the lossy colour methods (1-3) shared by encoder and decoder
(docs/colour-coding.md §6): the fixed-point RAHT, its quantiser, the coefficient contexts and the
transform-domain prediction. Method 3's mixing rules are in `raht_mixing`."""
from __future__ import annotations

import numpy as np
from numba import njit

from .colour_common import EG_PREFIX_CTX

FRAC_BITS = 6                     # RAHT means and coefficients carry 6 fraction bits
# BT.709 YCbCr, full range, in 1/4096: the lossy method codes the space the metric measures.
RGB_TO_YUV = np.array([[871, 2929, 296], [-469, -1579, 2048], [2048, -1860, -188]], dtype=np.int64)
YUV_TO_RGB = np.array([[4096, -1, 6450], [4096, -767, -1917], [4096, 7601, 0]], dtype=np.int64)
# qp → quantiser step in 1/64: the step doubles every 6 qp and qp 4 is a step of 1 (as in HEVC).
LEVEL_SCALE = np.array([40, 45, 51, 57, 64, 72], dtype=np.int64)
RATIO_BITS = 16                   # precision of sqrt(w / (w1 w2)) in the per-coefficient step
MEAN_LIMIT = 2048 << FRAC_BITS    # decoded means are clamped to ±this (legal streams stay inside)
COEF_LIMIT = 4096 << FRAC_BITS    # a dequantised coefficient beyond this marks the stream corrupt
MAX_COEF_BITS = 24                # Exp-Golomb prefix limit of a coefficient magnitude
# Coefficient contexts: channel × weight class × parent state × prediction state.
N_WCLASS = 16
N_PSTATE = 3
N_PRSTATE = 3
N_CTX_COEF = 3 * N_WCLASS * N_PSTATE * N_PRSTATE
COEF_UNARY = 6
N_MAG_CTX = 3 * N_WCLASS
RCTX_ZERO = 0
RCTX_ONE = RCTX_ZERO + N_CTX_COEF             # "magnitude is 1" flag
RCTX_MAG = RCTX_ONE + N_CTX_COEF              # unary bins of magnitude − 2
RCTX_EG = RCTX_MAG + N_MAG_CTX * COEF_UNARY
RCTX_SIGN = RCTX_EG + 3 * EG_PREFIX_CTX      # by channel and the prediction's sign
RCTX_DC = RCTX_SIGN + 9
# Method 2 only: zero and one flags of a coefficient whose parent is zero while the previous pair
# of its level is not (nonzero coefficients cluster), by channel × weight class × prediction state.
N_CTX_NB = 3 * N_WCLASS * N_PRSTATE
RCTX_NB_ZERO = RCTX_DC + 3 * 24
RCTX_NB_ONE = RCTX_NB_ZERO + N_CTX_NB
N_MODEL_RAHT = RCTX_NB_ONE + N_CTX_NB


@njit(cache=True, inline="always")
def _bitlen(v):
    n = 0
    while v > 0:
        v >>= 1
        n += 1
    return n


def qp_step(qp: int) -> int:
    """Quantiser step of qp in 1/64 units (qp 4 → 64, i.e. 1.0)."""
    return int(LEVEL_SCALE[qp % 6]) << (qp // 6)


def rgb_to_yuv_fixed(rgb: np.ndarray) -> np.ndarray:
    """N×3 RGB → N×3 int64 BT.709 Y, Cb, Cr with FRAC_BITS fraction bits (floor rounding)."""
    c = np.asarray(rgb, dtype=np.int64)
    return (c @ RGB_TO_YUV.T + (1 << (11 - FRAC_BITS))) >> (12 - FRAC_BITS)


def yuv_fixed_to_rgb(yuv: np.ndarray) -> np.ndarray:
    """Inverse of rgb_to_yuv_fixed, rounded and clipped to uint8."""
    c = np.asarray(yuv, dtype=np.int64)
    s = 12 + FRAC_BITS
    return np.clip((c @ YUV_TO_RGB.T + (1 << (s - 1))) >> s, 0, 255).astype(np.uint8)


@njit(cache=True, nogil=True)
def raht_pairs(codes, depth):
    """The merges of the binary RAHT tree over Morton codes, bottom-up.

    Returns (pairs int64 (N-1)×3 of leaf ranges [s, mid) + [mid, e), level_start int64 of length
    3·depth+1: pairs of level b are pairs[level_start[b]:level_start[b+1]]).
    """
    n = codes.shape[0]
    n_pairs = n - 1 if n > 0 else 0
    pairs = np.empty((n_pairs, 3), dtype=np.int64)
    levels = 3 * depth
    level_start = np.zeros(levels + 1, dtype=np.int64)
    starts = np.arange(n).astype(np.int64)
    m = n
    k = 0
    for b in range(levels):
        level_start[b] = k
        if m <= 1:
            continue
        new_m = 0
        p = 0
        while p < m:
            s = starts[p]
            if p + 1 < m and (codes[s] >> (b + 1)) == (codes[starts[p + 1]] >> (b + 1)):
                pairs[k, 0] = s
                pairs[k, 1] = starts[p + 1]
                pairs[k, 2] = starts[p + 2] if p + 2 < m else n
                k += 1
                p += 2
            else:
                p += 1
            starts[new_m] = s
            new_m += 1
        m = new_m
    level_start[levels] = k
    return pairs, level_start


@njit(cache=True, nogil=True)
def raht_forward(sig, pairs):
    """Bottom-up RAHT analysis: per pair, h = mean(right) − mean(left); the parent keeps the
    weighted mean. Returns (h (N-1)×3, dc 3)."""
    mean = sig.copy()
    h = np.zeros((pairs.shape[0], 3), dtype=np.int64)
    for p in range(pairs.shape[0]):
        s, mid, e = pairs[p, 0], pairs[p, 1], pairs[p, 2]
        w1 = mid - s
        w2 = e - mid
        w = e - s
        for ch in range(3):
            a = mean[s, ch]
            b = mean[mid, ch]
            h[p, ch] = b - a
            mean[s, ch] = (w1 * a + w2 * b + (w >> 1)) // w
    dc = np.zeros(3, dtype=np.int64)
    if sig.shape[0] > 0:
        dc[:] = mean[0]
    return h, dc


@njit(cache=True, nogil=True)
def isqrt(x):
    """floor(sqrt(x)) for 0 <= x < 2^62, exact (the float guess is corrected in integers)."""
    if x <= 0:
        return np.int64(0)
    r = np.int64(np.sqrt(np.float64(x)))
    while r * r > x:
        r -= 1
    while (r + 1) * (r + 1) <= x:
        r += 1
    return r


@njit(cache=True, inline="always")
def step_ratio(w1, w2):
    """sqrt((w1 + w2) / (w1 w2)) with RATIO_BITS fraction bits (floor)."""
    return isqrt(((w1 + w2) << (2 * RATIO_BITS)) // (w1 * w2))


@njit(cache=True, inline="always")
def coef_step(step, ratio):
    """Step of a coefficient: the qp step scaled by its ratio, rounded, at least 1."""
    s = (step * ratio + (1 << (RATIO_BITS - 1))) >> RATIO_BITS
    return s if s > 0 else np.int64(1)


@njit(cache=True, inline="always")
def coef_context(ch, w, pstate, prstate, near):
    """Zero-flag context from the channel, the node's weight class, the parent's |q| (0, 1, 2+;
    2 at the root) and the prediction state; `near` (method 2: parent zero, previous pair of the
    level nonzero) selects the N_CTX_NB contexts numbered from N_CTX_COEF on."""
    c = _bitlen(w) - 1
    wc = c if c < N_WCLASS else N_WCLASS - 1
    if near:
        return N_CTX_COEF + (ch * N_WCLASS + wc) * N_PRSTATE + prstate
    return ((ch * N_WCLASS + wc) * N_PSTATE + pstate) * N_PRSTATE + prstate


@njit(cache=True, inline="always")
def zero_ctx(ctx):
    """Model index of the zero flag of coefficient context ctx."""
    return RCTX_ZERO + ctx if ctx < N_CTX_COEF else RCTX_NB_ZERO + ctx - N_CTX_COEF


@njit(cache=True, inline="always")
def one_ctx(ctx):
    """Model index of the "magnitude > 1" flag of coefficient context ctx."""
    return RCTX_ONE + ctx if ctx < N_CTX_COEF else RCTX_NB_ONE + ctx - N_CTX_COEF


@njit(cache=True, inline="always")
def near_state(nbstate, pstate, p, ps, aq, ch):
    """Method 2's extra state: the parent's |q| is 0 and the previous pair of the level (ps is
    the level's first) has |q| > 0 in channel ch."""
    return nbstate and pstate == 0 and p > ps and aq[p - 1, ch] > 0


@njit(cache=True, inline="always")
def parent_state(pp, aq, ch):
    """|q| (at most 2) of channel ch in parent pair pp; 2 at the root (pp < 0)."""
    if pp < 0:
        return np.int64(2)
    return aq[pp, ch] if aq[pp, ch] < 2 else np.int64(2)


@njit(cache=True, inline="always")
def prev2_state(p, ps, aq, ch):
    """Method 3: 1 when the pair two before p in its level (ps is the level's first) has |q| > 0
    in channel ch."""
    return 1 if p - 2 >= ps and aq[p - 2, ch] > 0 else 0


@njit(cache=True, inline="always")
def sign_context(ch, hp):
    return RCTX_SIGN + 3 * ch + (0 if hp < 0 else (1 if hp == 0 else 2))


@njit(cache=True, inline="always")
def pred_state(hp, step):
    """0 when the prediction is below half a step, 1 below two steps, else 2."""
    a = hp if hp >= 0 else -hp
    if 2 * a < step:
        return 0
    return 1 if a < 2 * step else 2


@njit(cache=True, inline="always")
def mag_context(ch, w):
    c = _bitlen(w) - 1
    wc = c if c < N_WCLASS else N_WCLASS - 1
    return (ch * N_WCLASS + wc) * COEF_UNARY


# Transform-domain prediction (§6.3): before a node is split along an axis, the difference of
# its halves is predicted from the node's neighbours along that axis at the parent level, as the
# slope of a linear fit: both neighbours (m+ − m−)·PRED_BOTH/8, one neighbour
# (m± − m)·PRED_ONE/8.
PRED_BOTH = 2
PRED_ONE = 2
_AXIS_MASK = 0x4924924924924924   # key bits 2, 5, 8, ...: the split axis in parent-level keys


@njit(cache=True, inline="always")
def _find_node_from(ncodes, m, shift, key, j):
    """Index of the node with parent-level key `key` among the m current nodes, or -1, for a
    key after (greater than that of node j) or before node j: gallops away from j (axis
    neighbours are mostly a few nodes away in Morton order), then bisects."""
    if (ncodes[j] >> shift) < key:
        lo = j + 1
        step = 1
        hi = j + 1
        while hi < m and (ncodes[hi] >> shift) < key:
            lo = hi + 1
            step <<= 1
            hi = j + step
        if hi > m:
            hi = m
    else:
        hi = j
        step = 1
        lo = j - 1
        while lo >= 0 and (ncodes[lo] >> shift) >= key:
            hi = lo
            step <<= 1
            lo = j - step
        lo = lo + 1 if lo >= 0 else 0
    while lo < hi:
        mid = (lo + hi) >> 1
        if (ncodes[mid] >> shift) < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < m and (ncodes[lo] >> shift) == key:
        return lo
    return -1


@njit(cache=True, nogil=True)
def raht_buffers(codes, pairs, features):
    """Working arrays of the top-down RAHT pass, the same for encoder and decoder: parent pair
    of each node, last coded |q| per pair, node starts and codes of the current level, scratch,
    the level's predictions, curvatures and neighbour states (method 3's features: empty
    unless `features`), and the node count (the root node: one when there are voxels)."""
    n = codes.shape[0]
    par = np.full(n, -1, dtype=np.int64)
    aq = np.zeros((pairs.shape[0], 3), dtype=np.int64)
    nodes = np.zeros(n, dtype=np.int64)
    ncodes = np.zeros(n, dtype=np.int64)
    tmp = np.zeros(n, dtype=np.int64)
    hpred = np.zeros((n, 3), dtype=np.int64)
    nf = n if features else 0
    hcurv = np.zeros((nf, 3), dtype=np.int32)    # |curvature| < 2^20 (means are clamped)
    hnst = np.zeros((nf, 3), dtype=np.uint8)
    m = 1 if n > 0 else 0
    if n > 0:
        ncodes[0] = codes[0]
    return par, aq, nodes, ncodes, tmp, hpred, hcurv, hnst, m


@njit(cache=True, nogil=True)
def raht_level_predict(codes, nodes, ncodes, m, b, levels, pairs, ps, pe, mean, hpred, par, aq,
                       hcurv, hnst, features):
    """Predicted coefficients hpred[p - ps] of the pairs ps..pe-1 that split level-(b+1) nodes
    along the axis of Morton bit b, from the means of that level (before any is split). With
    `features` (method 3's contexts) also, per pair and channel: hcurv, the curvature
    |m+ + m− − 2m| along the axis (0 without both neighbours), and hnst, the largest |q| (at
    most 2) of the pairs that made the neighbours."""
    shift = b + 1
    nbits = levels - shift
    full = (np.int64(1) << nbits) - 1
    amask = _AXIS_MASK & full
    other = full & ~amask
    j = 0                             # the node the pair splits (both lists in Morton order)
    for p in range(ps, pe):
        s = pairs[p, 0]
        while nodes[j] != s:
            j += 1
        key = codes[s] >> shift
        kp = (key | other) + 4
        ip = -1
        if (kp >> nbits) == 0:
            ip = _find_node_from(ncodes, m, shift, (kp & amask) | (key & other), j)
        im = -1
        if (key & amask) != 0:
            im = _find_node_from(ncodes, m, shift, (((key & amask) - 4) & amask) | (key & other),
                                 j)
        made_p = par[nodes[ip]] if ip >= 0 else -1
        made_m = par[nodes[im]] if im >= 0 else -1
        for ch in range(3):
            c = mean[s, ch]
            if features:
                st = 0
                if made_p >= 0:
                    st = aq[made_p, ch]
                if made_m >= 0 and aq[made_m, ch] > st:
                    st = aq[made_m, ch]
                hnst[p - ps, ch] = st if st < 2 else 2
                cv = 0
                if ip >= 0 and im >= 0:
                    cv = mean[nodes[ip], ch] + mean[nodes[im], ch] - 2 * c
                hcurv[p - ps, ch] = cv if cv >= 0 else -cv
            if ip >= 0 and im >= 0:
                d = mean[nodes[ip], ch] - mean[nodes[im], ch]
                hpred[p - ps, ch] = (d * PRED_BOTH + 4) >> 3
            elif ip >= 0:
                hpred[p - ps, ch] = ((mean[nodes[ip], ch] - c) * PRED_ONE + 4) >> 3
            elif im >= 0:
                hpred[p - ps, ch] = ((c - mean[nodes[im], ch]) * PRED_ONE + 4) >> 3
            else:
                hpred[p - ps, ch] = 0


@njit(cache=True, nogil=True)
def raht_split_nodes(codes, nodes, ncodes, m, pairs, ps, pe, tmp):
    """The node list after the pairs ps..pe-1 split their nodes (both lists in Morton order)."""
    k = 0
    p = ps
    for i in range(m):
        tmp[k] = nodes[i]
        k += 1
        if p < pe and pairs[p, 0] == nodes[i]:
            tmp[k] = pairs[p, 1]
            k += 1
            p += 1
    for i in range(k):
        nodes[i] = tmp[i]
        ncodes[i] = codes[tmp[i]]
    return k


@njit(cache=True, inline="always")
def raht_synthesis(mean, s, mid, w1, w2, ch, hh):
    """Split the mean at s into its halves at s and mid, given their difference hh (clamped)."""
    w = w1 + w2
    m1 = mean[s, ch] - (w2 * hh + (w >> 1)) // w
    m2 = m1 + hh
    mean[s, ch] = min(max(m1, -MEAN_LIMIT), MEAN_LIMIT)
    mean[mid, ch] = min(max(m2, -MEAN_LIMIT), MEAN_LIMIT)

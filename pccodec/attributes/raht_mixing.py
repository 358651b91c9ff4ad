"""Method 3 of the lossy colour coding (docs/colour-coding.md §6.5): the zero and one flags of
a RAHT coefficient mix several models' probabilities (pccodec.entropy.mixer)."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy.mixer import mix, mix_update, new_mixer, stretch
from ..entropy.rangecoder import model_p1, model_update
from .raht_common import (N_MODEL_RAHT, N_PSTATE, coef_context, near_state, one_ctx,
                          parent_state, pred_state, prev2_state, zero_ctx)

# Method 3 only: the zero flag's probability mixes the method-2 context with four more models
# (pccodec.entropy.mixer), each indexed by what little it sees, so that none dilutes the others:
#   A (luma/chroma, level, curvature class), B (luma/chroma, level, neighbours' parent state,
#   parent state), C (luma/chroma, parent state, previous-pair state, the pair before it),
#   D (luma/chroma, level, prediction class). One weight set per channel × parent state.
N_LEVEL = 63                      # binary RAHT levels of a 21-bit grid
CURV_EDGES = np.array([4, 8, 16, 32, 64], dtype=np.int64)         # 8·|curvature| / step
HPC_EDGES = np.array([2, 4, 8, 12, 16, 24, 32], dtype=np.int64)   # 8·|prediction| / step
N_CURV = CURV_EDGES.shape[0] + 1
N_HPC = HPC_EDGES.shape[0] + 1
RCTX_MIX_A = N_MODEL_RAHT
RCTX_MIX_B = RCTX_MIX_A + 2 * N_LEVEL * N_CURV
RCTX_MIX_C = RCTX_MIX_B + 2 * N_LEVEL * 3 * N_PSTATE
RCTX_MIX_D = RCTX_MIX_C + 2 * N_PSTATE * 2 * 2
# The one flag ("magnitude > 1") mixes its method-2 context with models like A, B and D.
RCTX_ONE_A = RCTX_MIX_D + 2 * N_LEVEL * N_HPC
RCTX_ONE_B = RCTX_ONE_A + 2 * N_LEVEL * N_CURV
RCTX_ONE_D = RCTX_ONE_B + 2 * N_LEVEL * 3 * N_PSTATE
N_MODEL_RAHT_MIX = RCTX_ONE_D + 2 * N_LEVEL * N_HPC
N_MIX_ZERO = 5                    # models of a zero flag
N_MIX_ONE = 4                     # models of a one flag
N_MIX_INPUTS = N_MIX_ZERO + 1     # weights per set (the one flag's mixer uses N_MIX_ONE + 1)
N_MIX_SETS = 3 * N_PSTATE         # zero-flag sets, then as many one-flag sets


@njit(cache=True, inline="always")
def _edge_class(v, edges):
    """Number of edges <= v."""
    k = 0
    while k < edges.shape[0] and v >= edges[k]:
        k += 1
    return k


def raht_mixer() -> np.ndarray:
    """Fresh mixer weights of a RAHT payload: the zero flags' sets, then the one flags'."""
    return new_mixer(2 * N_MIX_SETS, N_MIX_INPUTS)


@njit(cache=True, inline="always")
def mix_contexts(zctx, octx, ch, b, curv, nst, pst, near, prev2, hp, step, zc, oc):
    """Fill zc with the five model rows of a coefficient's zero flag and oc with the four of
    its one flag (zctx, octx: their method-2 contexts); return the zero flag's weight set (the
    one flag's is N_MIX_SETS more)."""
    c = 0 if ch == 0 else 1
    a = hp if hp >= 0 else -hp
    lb = c * N_LEVEL + b
    kc = _edge_class((8 * curv) // step, CURV_EDGES)
    kh = _edge_class((8 * a) // step, HPC_EDGES)
    zc[0] = zctx
    zc[1] = RCTX_MIX_A + lb * N_CURV + kc
    zc[2] = RCTX_MIX_B + (lb * 3 + nst) * N_PSTATE + pst
    zc[3] = RCTX_MIX_C + ((c * N_PSTATE + pst) * 2 + near) * 2 + prev2
    zc[4] = RCTX_MIX_D + lb * N_HPC + kh
    oc[0] = octx
    oc[1] = RCTX_ONE_A + lb * N_CURV + kc
    oc[2] = RCTX_ONE_B + (lb * 3 + nst) * N_PSTATE + pst
    oc[3] = RCTX_ONE_D + lb * N_HPC + kh
    return ch * N_PSTATE + pst


@njit(cache=True, inline="always")
def coef_contexts(nbstate, mixmode, pp, p, ps, aq, ch, w, b, hp, step, hcurv, hnst, zc, oc):
    """Context of the coefficient of pair p (parent pair pp, level b starting at pair ps, node
    weight w), channel ch, and its weight set; for method 3 (mixmode) zc and oc get the rows of
    its mixed zero and one flags, from the level's features hcurv, hnst."""
    pst = parent_state(pp, aq, ch)
    near = near_state(nbstate, pst, p, ps, aq, ch)
    ctx = coef_context(ch, w, pst, pred_state(hp, step), near)
    sel = 0
    if mixmode:
        sel = mix_contexts(zero_ctx(ctx), one_ctx(ctx), ch, b, np.int64(hcurv[p - ps, ch]),
                           np.int64(hnst[p - ps, ch]), pst, near, prev2_state(p, ps, aq, ch), hp,
                           step, zc, oc)
    return ctx, sel


@njit(cache=True, inline="always")
def mix_predict(model, weights, ctx, n, sel, s):
    """12-bit mixed probability of a 1 from the n model rows ctx; fills s[0..n] with the
    stretched inputs and the bias."""
    for k in range(n):
        s[k] = stretch(model_p1(model, ctx[k]))
    s[n] = 256
    return mix(weights, sel, s, n + 1)


@njit(cache=True, inline="always")
def mix_learn(model, weights, ctx, n, sel, s, p12, bit):
    for k in range(n):
        model_update(model, ctx[k], bit)
    mix_update(weights, sel, s, n + 1, p12, bit)

"""Inter RAHT (docs/colour-coding.md §6.7, ref_mode 3, version 1.7): a predicted frame's RAHT
coefficients are predicted from those of its reference colours, transformed by the same
fixed-point RAHT over the same tree, blended level by level with the intra prediction by an
encoder-chosen weight. Shared by encoder and decoder."""
from __future__ import annotations

import numpy as np
from numba import njit

from .raht_mixing import N_MODEL_RAHT_MIX

WEIGHT_SHIFT = 3                   # blend weights are in eighths
MAX_WEIGHT = 1 << WEIGHT_SHIFT     # weight 8: the reference's coefficient alone
WEIGHT_PREFIX_CTX = 3              # Exp-Golomb prefix contexts of a level's weight, per channel
WEIGHT_MAX_BITS = 3                # prefix limit: 8 − weight ≤ 14 parses, > 8 is an error
RCTX_WEIGHT = N_MODEL_RAHT_MIX     # the weights' contexts follow method 3's
N_MODEL_RAHT_INTER = RCTX_WEIGHT + 3 * WEIGHT_PREFIX_CTX


@njit(cache=True, inline="always")
def weight_context(ch):
    return RCTX_WEIGHT + ch * WEIGHT_PREFIX_CTX


@njit(cache=True, nogil=True)
def blend_level(hpred, href, ps, pe, ch, k):
    """Channel ch of the level's predictions hpred[0 .. pe − ps) (intra, from §6.3) moved
    towards the reference's coefficients href[ps .. pe) by k eighths."""
    if k == 0:
        return
    for p in range(ps, pe):
        hi = hpred[p - ps, ch]
        hpred[p - ps, ch] = hi + ((k * (href[p, ch] - hi) + (MAX_WEIGHT >> 1)) >> WEIGHT_SHIFT)


def no_reference() -> np.ndarray:
    """The kernels' href argument when a payload is not inter-coded."""
    return np.zeros((0, 3), dtype=np.int64)

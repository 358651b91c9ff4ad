"""Rules of the lossless colour method (method 0) shared by encoder and decoder
(docs/colour-coding.md §3-§5): the YCoCg-R transform, the predictor weights over the
neighbours `neighbour_search` finds, the residual contexts and the model layout."""
from __future__ import annotations

import numpy as np
from numba import njit

from .colour_common import EG_PREFIX_CTX

# Predictor weight by squared distance: about 144 / d^4, i.e. close voxels dominate (measured:
# the JPEG noise in the loot colours is spatially correlated, so the nearest voxel predicts best).
WEIGHT_BY_D2 = np.array([0, 144, 36, 16, 9, 5, 4, 2, 2, 1, 1, 1, 1], dtype=np.int64)

# --- Residual contexts (§5) -----------------------------------------------------------------
N_ACT = 10                        # activity classes from the neighbours' residual magnitudes
N_CROSS = 6                       # classes of the already-coded channels' residual magnitudes
N_CTX_Y = N_ACT
# Bit lengths capped at the class counts, by table: ACT_CLASS[v] = min(bitlen(v), N_ACT - 1) and
# CROSS_CLASS[v] = min(bitlen(v), N_CROSS - 1); larger v take the last entry (same class).
ACT_CLASS = np.array([min(v.bit_length(), N_ACT - 1) for v in range(1 << (N_ACT - 1))],
                     dtype=np.int64)
CROSS_CLASS = np.array([min(v.bit_length(), N_CROSS - 1) for v in range(1 << (N_CROSS - 1))],
                       dtype=np.int64)
N_CTX_C = N_ACT * N_CROSS
N_CTX = N_CTX_Y + 2 * N_CTX_C     # per binarisation step: Y, Co, Cg
UNARY_BINS = 14                   # magnitude bins coded in unary with their own contexts
MAX_RESIDUAL_BITS = 12            # Exp-Golomb tail of a magnitude: at most 12 prefix bits
# Model array layout: one int32 model with these regions.
CTX_ZERO = 0
CTX_SIGN = CTX_ZERO + N_CTX
CTX_MAG = CTX_SIGN + 3
CTX_EG = CTX_MAG + N_CTX * UNARY_BINS
N_MODEL_DPCM = CTX_EG + 3 * EG_PREFIX_CTX
# Legal range of a decoded Y/Co/Cg value (residual modes double the intra range).
VALUE_LIMIT = 1024


# --- YCoCg-R (§3): a reversible integer colour transform ------------------------------------
def rgb_to_ycocg(rgb: np.ndarray) -> np.ndarray:
    """N×3 RGB → N×3 int32 (Y 0..255, Co and Cg −255..255), exactly invertible."""
    c = np.asarray(rgb, dtype=np.int32)
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    co = r - b
    t = b + (co >> 1)
    cg = g - t
    y = t + (cg >> 1)
    return np.stack([y, co, cg], axis=1)


@njit(cache=True, inline="always")
def ycocg_inverse(y, co, cg):
    """One voxel's inverse YCoCg-R: (r, g, b), possibly outside 0..255 for lossy values."""
    t = y - (cg >> 1)
    g = cg + t
    b = t - (co >> 1)
    return b + co, g, b


# --- Prediction and contexts (§5) ---------------------------------------------------------------
@njit(cache=True, inline="always")
def gather_neighbours(nb, nd, i, qs, ws):
    """Copy voxel i's neighbours and their weights into qs, ws; returns (count, weight sum)."""
    m = 0
    wsum = 0
    for r in range(nb.shape[1]):
        q = nb[i, r]
        if q < 0:
            break
        qs[m] = q
        ws[m] = WEIGHT_BY_D2[nd[i, r]]
        wsum += ws[m]
        m += 1
    return m, wsum


@njit(cache=True, inline="always")
def predict(val, qs, ws, m, wsum, ch, fallback):
    """Weighted mean of the neighbours' values of channel ch, rounded half up (floor division)."""
    if m == 0:
        return fallback
    s = 0
    for t in range(m):
        s += ws[t] * val[qs[t], ch]
    return (s + (wsum >> 1)) // wsum


@njit(cache=True, inline="always")
def activity_class(absres, qs, m, ch):
    """Class 0..N_ACT-1 of the neighbours' mean |residual| in channel ch (2 × mean, bit length)."""
    if m == 0:
        return N_ACT - 1
    s = 0
    for t in range(m):
        s += absres[qs[t], ch]
    return ACT_CLASS[min((2 * s) // m, ACT_CLASS.shape[0] - 1)]


@njit(cache=True, inline="always")
def residual_context(act, cross, ch):
    """Context index of channel ch from its activity class and the earlier channels' |residual|."""
    if ch == 0:
        return act
    c = CROSS_CLASS[min(cross, CROSS_CLASS.shape[0] - 1)]
    return N_CTX_Y + (ch - 1) * N_CTX_C + act * N_CROSS + c

"""Rules of the Morton Haar colour (docs/fast-profile.md §3) shared by its encoder and decoder:
the level layout of the S-transform along the Morton order, the contexts and model layout."""
from __future__ import annotations

import numpy as np
from numba import njit

REF_INTRA = 0
REF_CARRIED = 1                  # residual on the colours carried from the prediction
MAX_LEVELS = 32
HEADER_FIXED = 2                 # ref_mode, n_levels
DC_BYTES = 6                     # dc[3]: i16 each
VALUE_LIMIT = 1 << 15            # |reconstructed YCoCg value| (residual modes included)
MAG_MAX_BITS = 16                # prefix limit of |q| - 1
LEVEL_CLASSES = 8
N_ZERO = LEVEL_CLASSES * 3 * 3 * 3
CTX_ZERO = 0
CTX_SIGN = CTX_ZERO + N_ZERO
CTX_MAG = CTX_SIGN + 3
MAG_PREFIX_CTX = 4
N_COLOUR_CONTEXTS = CTX_MAG + LEVEL_CLASSES * 3 * MAG_PREFIX_CTX


def n_levels(n: int) -> int:
    return 0 if n <= 1 else int(n - 1).bit_length()


def level_layout(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(length m_k of each level's sequence, offset of its first pair among all pairs), k = 1..K
    at index k-1; pairs of level k: m_k // 2."""
    k = n_levels(n)
    m = np.empty(k + 1, dtype=np.int64)
    off = np.zeros(k + 1, dtype=np.int64)
    m[0] = n
    for i in range(k):
        m[i + 1] = (m[i] + 1) // 2
        off[i + 1] = off[i] + m[i] // 2
    return m, off


@njit(cache=True, inline="always")
def zero_context(k, ch, prev, par):
    lc = k - 1 if k - 1 < LEVEL_CLASSES - 1 else LEVEL_CLASSES - 1
    return CTX_ZERO + ((lc * 3 + ch) * 3 + prev) * 3 + par


@njit(cache=True, inline="always")
def mag_context(k, ch):
    lc = k - 1 if k - 1 < LEVEL_CLASSES - 1 else LEVEL_CLASSES - 1
    return CTX_MAG + (lc * 3 + ch) * MAG_PREFIX_CTX


@njit(cache=True, inline="always")
def clamp2(q):
    a = q if q >= 0 else -q
    return a if a < 2 else 2

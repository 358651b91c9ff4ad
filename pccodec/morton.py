"""Morton codes, the decode order of every voxel list (docs/bitstream.md §8). Shared by
encoder and decoder; numpy + numba only.

The code interleaves coordinate bits from the most significant level down, x before y before z
at each level. Coordinates must lie in [0, 2^21), so a code fits in 63 bits; the order does not
depend on the grid size (high zero bits interleave to zero).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def spread3(v):
    """Bits of v (< 2^21) moved to every third position."""
    v &= 0x1FFFFF
    v = (v | (v << 32)) & 0x1F00000000FFFF
    v = (v | (v << 16)) & 0x1F0000FF0000FF
    v = (v | (v << 8)) & 0x100F00F00F00F00F
    v = (v | (v << 4)) & 0x10C30C30C30C30C3
    v = (v | (v << 2)) & 0x1249249249249249
    return v


@njit(cache=True, inline="always")
def compact3(v):
    """Inverse of spread3: every third bit of v gathered into the low 21 bits."""
    v &= 0x1249249249249249
    v = (v | (v >> 2)) & 0x10C30C30C30C30C3
    v = (v | (v >> 4)) & 0x100F00F00F00F00F
    v = (v | (v >> 8)) & 0x1F0000FF0000FF
    v = (v | (v >> 16)) & 0x1F00000000FFFF
    v = (v | (v >> 32)) & 0x1FFFFF
    return v


@njit(cache=True, nogil=True)
def morton_voxels(codes):
    """N×3 int64 positions of Morton codes: the inverse of morton_codes."""
    out = np.empty((codes.shape[0], 3), dtype=np.int64)
    for i in range(codes.shape[0]):
        c = codes[i]
        out[i, 0] = compact3(c >> 2)
        out[i, 1] = compact3(c >> 1)
        out[i, 2] = compact3(c)
    return out


@njit(cache=True, nogil=True)
def _codes(vox):
    out = np.empty(vox.shape[0], dtype=np.int64)
    for i in range(vox.shape[0]):
        out[i] = (spread3(vox[i, 0]) << 2) | (spread3(vox[i, 1]) << 1) | spread3(vox[i, 2])
    return out


def morton_codes(voxels: np.ndarray) -> np.ndarray:
    """Morton code of each voxel (N×3 integers in [0, 2^21))."""
    return _codes(np.ascontiguousarray(voxels, dtype=np.int64).reshape(-1, 3))

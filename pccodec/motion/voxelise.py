"""Voxelisation of a deformed cloud: drop points off the grid, sort in Morton order, merge
duplicates with an integer colour average. Decoder side (numpy + numba only).

Morton order: the code interleaves the coordinate bits from the most significant down, x before
y before z at each level. Colours of voxels that land on the same cell are averaged per channel
as (sum + count // 2) // count, which does not depend on the order the points arrive in.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..morton import compact3, spread3


@njit(cache=True, nogil=True)
def _grid_codes(pts, depth):
    """Morton codes of the points on the 2^depth grid, and their indices."""
    lim = np.int64(1) << depth
    codes = np.empty(pts.shape[0], dtype=np.int64)
    idx = np.empty(pts.shape[0], dtype=np.int64)
    m = 0
    for i in range(pts.shape[0]):
        x = pts[i, 0]
        y = pts[i, 1]
        z = pts[i, 2]
        if 0 <= x < lim and 0 <= y < lim and 0 <= z < lim:
            codes[m] = (spread3(x) << 2) | (spread3(y) << 1) | spread3(z)
            idx[m] = i
            m += 1
    return codes[:m], idx[:m]


@njit(cache=True, nogil=True)
def _merge_kernel(codes, idx, cols, has_colour):
    """Sorted codes (with the index of the point each came from) -> unique voxels, colours."""
    m = codes.shape[0]
    out_v = np.empty((m, 3), dtype=np.int64)
    out_c = np.empty((m if has_colour else 0, 3), dtype=np.uint8)
    u = 0
    i = 0
    while i < m:
        j = i
        s0 = np.int64(0)
        s1 = np.int64(0)
        s2 = np.int64(0)
        while j < m and codes[j] == codes[i]:
            if has_colour:
                s0 += np.int64(cols[idx[j], 0])
                s1 += np.int64(cols[idx[j], 1])
                s2 += np.int64(cols[idx[j], 2])
            j += 1
        out_v[u, 0] = compact3(codes[i] >> 2)
        out_v[u, 1] = compact3(codes[i] >> 1)
        out_v[u, 2] = compact3(codes[i])
        if has_colour:
            cnt = j - i
            out_c[u, 0] = (s0 + cnt // 2) // cnt
            out_c[u, 1] = (s1 + cnt // 2) // cnt
            out_c[u, 2] = (s2 + cnt // 2) // cnt
        u += 1
        i = j
    return out_v[:u].copy(), out_c[:u].copy()


def voxelise(points: np.ndarray, colours: np.ndarray | None,
             depth: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Unique on-grid voxels of `points` (int64 N×3) in Morton order, with merged colours."""
    pts = np.ascontiguousarray(points, dtype=np.int64).reshape(-1, 3)
    has = colours is not None
    cols = (np.ascontiguousarray(colours, dtype=np.uint8) if has
            else np.zeros((0, 3), dtype=np.uint8))
    codes, idx = _grid_codes(pts, depth)
    # The merge does not depend on the order of equal codes, so any sort will do; packing the
    # index under the code lets numpy sort plain integers, which is much faster than argsort.
    idx_bits = max(1, int(pts.shape[0]).bit_length())
    if 3 * depth + idx_bits <= 63:
        key = np.sort((codes << idx_bits) | idx)
        codes, idx = key >> idx_bits, key & ((1 << idx_bits) - 1)
    else:
        order = np.argsort(codes, kind="stable")
        codes, idx = codes[order], idx[order]
    v, c = _merge_kernel(codes, idx, cols, has)
    return v, (c if has else None)

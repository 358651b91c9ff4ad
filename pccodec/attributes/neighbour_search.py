"""The causal neighbour search of the lossless method (docs/colour-coding.md §4).

For each voxel in Morton order, its nearest earlier voxels within a small window: the decoder
runs it too, so its order and tie rules are part of the bitstream. A parallel numba kernel,
serialised by a module lock (see find_neighbours).
"""
from __future__ import annotations

import threading

import numpy as np
from numba import njit, prange

K_NEIGHBOURS = 4                  # predict from up to this many nearest causal voxels
SEARCH_RADIUS = 2                 # Chebyshev radius of the search window
BLOCK_BITS = 4                    # the search walks 16×16×16 blocks (Morton code >> 12)


@njit(cache=True, nogil=True)
def _morton3(x, y, z, nbits):
    code = np.int64(0)
    for b in range(nbits):
        code |= ((((x >> b) & 1) << (3 * b + 2)) | (((y >> b) & 1) << (3 * b + 1))
                 | (((z >> b) & 1) << (3 * b)))
    return code


@njit(cache=True, nogil=True)
def _find_block(bcodes, hi, key):
    """Index of `key` in the sorted bcodes[0:hi], or -1."""
    lo = 0
    while lo < hi:
        mid = (lo + hi) >> 1
        if bcodes[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < bcodes.shape[0] and bcodes[lo] == key:
        return lo
    return -1


def _window_offsets() -> tuple[np.ndarray, np.ndarray]:
    """The search window's offsets sorted by squared distance, as linear steps in the block's
    local map (side WINDOW) and their squared distances."""
    r = SEARCH_RADIUS
    offs = np.array([(a, b, c) for a in range(-r, r + 1) for b in range(-r, r + 1)
                     for c in range(-r, r + 1) if (a, b, c) != (0, 0, 0)], dtype=np.int64)
    d2 = (offs ** 2).sum(axis=1)
    o = np.argsort(d2, kind="stable")
    offs, d2 = offs[o], d2[o]
    return (offs[:, 0] * WINDOW + offs[:, 1]) * WINDOW + offs[:, 2], d2


WINDOW = (1 << BLOCK_BITS) + 2 * SEARCH_RADIUS
OFF_LIN, OFF_D2 = _window_offsets()


@njit(cache=True, nogil=True)
def _blocks(codes):
    """First voxel index of each BLOCK_BITS block (and n at the end) and the blocks' codes."""
    n = codes.shape[0]
    shift = 3 * BLOCK_BITS
    nblk = 1
    for i in range(1, n):
        if (codes[i] >> shift) != (codes[i - 1] >> shift):
            nblk += 1
    starts = np.empty(nblk + 1, dtype=np.int64)
    bcodes = np.empty(nblk, dtype=np.int64)
    j = 0
    starts[0] = 0
    bcodes[0] = codes[0] >> shift
    for i in range(1, n):
        if (codes[i] >> shift) != (codes[i - 1] >> shift):
            j += 1
            starts[j] = i
            bcodes[j] = codes[i] >> shift
    starts[nblk] = n
    return starts, bcodes


@njit(cache=True, nogil=True)
def _search_blocks(coords, starts, bcodes, depth, off_lin, off_d2, j0, j1, nb, nd):
    """Neighbours of the voxels of blocks j0..j1-1 (rows of nb, nd that no other call writes)."""
    k = K_NEIGHBOURS
    bbits = depth - BLOCK_BITS if depth > BLOCK_BITS else 0
    lim = np.int64(1) << bbits
    w = WINDOW
    # Local map of the window around the current block: entry a holds voxel slot[a] when
    # stamp[a] == current block (stamps spare clearing the map for every block).
    stamp = np.full(w * w * w, -1, dtype=np.int64)
    slot = np.zeros(w * w * w, dtype=np.int64)
    bd = np.empty(k, dtype=np.int64)
    bi = np.empty(k, dtype=np.int64)
    n_off = off_lin.shape[0]
    for j in range(j0, j1):
        s = starts[j]
        bx = coords[s, 0] >> BLOCK_BITS
        by = coords[s, 1] >> BLOCK_BITS
        bz = coords[s, 2] >> BLOCK_BITS
        x0 = (bx << BLOCK_BITS) - SEARCH_RADIUS
        y0 = (by << BLOCK_BITS) - SEARCH_RADIUS
        z0 = (bz << BLOCK_BITS) - SEARCH_RADIUS
        for t in range(27):
            cx = bx + t // 9 - 1
            cy = by + (t // 3) % 3 - 1
            cz = bz + t % 3 - 1
            if cx < 0 or cy < 0 or cz < 0 or cx >= lim or cy >= lim or cz >= lim:
                continue
            key = _morton3(cx, cy, cz, bbits)
            if key > bcodes[j]:               # later blocks hold no earlier voxel
                continue
            b = _find_block(bcodes, j + 1, key)
            if b < 0:
                continue
            for q in range(starts[b], starts[b + 1]):
                lx = coords[q, 0] - x0
                ly = coords[q, 1] - y0
                lz = coords[q, 2] - z0
                if lx < 0 or ly < 0 or lz < 0 or lx >= w or ly >= w or lz >= w:
                    continue
                a = (lx * w + ly) * w + lz
                stamp[a] = j
                slot[a] = q
        for i in range(s, starts[j + 1]):
            centre = ((coords[i, 0] - x0) * w + (coords[i, 1] - y0)) * w + (coords[i, 2] - z0)
            m = 0
            for u in range(n_off):
                d2 = off_d2[u]
                if m == k and d2 > bd[k - 1]:
                    break                     # offsets come nearest first: the list is final
                a = centre + off_lin[u]
                if stamp[a] != j:
                    continue
                q = slot[a]
                if q >= i:
                    continue
                if m == k and bd[k - 1] == d2 and bi[k - 1] > q:
                    continue
                # insert: by d2 ascending, then index descending; the last entry drops off
                p = m if m < k else k - 1
                while p > 0 and (bd[p - 1] > d2 or (bd[p - 1] == d2 and bi[p - 1] < q)):
                    bd[p] = bd[p - 1]
                    bi[p] = bi[p - 1]
                    p -= 1
                bd[p] = d2
                bi[p] = q
                if m < k:
                    m += 1
            for r in range(m):
                nb[i, r] = bi[r]
                nd[i, r] = bd[r]


# Blocks are searched independently, in chunks spread over the CPU's threads; the result does
# not depend on the split.
N_SEARCH_CHUNKS = 16
_SEARCH_LOCK = threading.Lock()


@njit(cache=True, nogil=True, parallel=True)
def _find_neighbours(coords, codes, depth, off_lin, off_d2):
    n = coords.shape[0]
    nb = np.full((n, K_NEIGHBOURS), -1, dtype=np.int32)
    nd = np.zeros((n, K_NEIGHBOURS), dtype=np.int32)
    if n == 0:
        return nb, nd
    starts, bcodes = _blocks(codes)
    nblk = bcodes.shape[0]
    for c in prange(N_SEARCH_CHUNKS):
        _search_blocks(coords, starts, bcodes, depth, off_lin, off_d2,
                       nblk * c // N_SEARCH_CHUNKS, nblk * (c + 1) // N_SEARCH_CHUNKS, nb, nd)
    return nb, nd


def find_neighbours(coords: np.ndarray, codes: np.ndarray,
                    depth: int) -> tuple[np.ndarray, np.ndarray]:
    """For each voxel (Morton order), its K_NEIGHBOURS nearest earlier voxels within Chebyshev
    distance SEARCH_RADIUS, nearest first; ties go to the later (more recently decoded) voxel.

    Returns (nb int32 N×K, d2 int32 N×K); unused slots hold nb = -1, d2 = 0.
    """
    # One search at a time: it already uses every core, and numba's workqueue threading
    # layer aborts when two threads launch parallel kernels at once (frame threads).
    with _SEARCH_LOCK:
        return _find_neighbours(np.ascontiguousarray(coords, dtype=np.int64), codes, depth,
                                OFF_LIN, OFF_D2)

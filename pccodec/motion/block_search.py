"""Encoder side of block motion (docs/motion-prediction.md §6.1): for each block of the skinned
prediction, the integer offset within a radius that lands most of its voxels on target voxels.

A numba kernel and its plain-Python reference (`search_block_offsets_reference`), which a test
checks against each other. Neither is normative: any offsets are a valid stream.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..morton import morton_codes, spread3
from .block_motion import apply_block_motion

BLOCK_LOG2 = 4          # with a tolerance, 16³ blocks: 8³ costs three times the offsets, 32³
                        # fits worse
BLOCK_LOG2_LOSSLESS = 5  # lossless, 32³: a voxel landed on the target saves far fewer bits
                         # there, so 16³ blocks' offsets cost as much as they save
RADIUS = 3              # 343 candidates: on loot 6 % fewer bits than 2, as good as 4
MIN_GAIN = 32           # a block moves only when that lands this many more voxels on the target
                        # (loot, tolerance 1.8: fewer bits than 2, 8 or 64; lossless 32³: 16
                        # and 48 are within 0.03 % of it)


def offset_order(radius: int) -> np.ndarray:
    """Every offset of [-radius, radius]³, the shortest (L1) first, ties in lexicographic
    order: the search keeps the first of equally good offsets, so zero wins ties."""
    r = range(-radius, radius + 1)
    offs = [(x, y, z) for x in r for y in r for z in r]
    offs.sort(key=lambda o: (abs(o[0]) + abs(o[1]) + abs(o[2]), o))
    return np.array(offs, dtype=np.int64)


def _sorted_by_block(v: np.ndarray, block_log2: int):
    cells = morton_codes(v) >> (3 * block_log2)
    order = np.argsort(cells, kind="stable")
    return np.ascontiguousarray(v[order]), np.ascontiguousarray(cells[order])


def _spread_table(width: int, field_bits: int) -> np.ndarray:
    """Bit k of a 7-bit chunk moved to bit k·field_bits: a row window's hits become counter
    increments."""
    t = np.zeros(128, dtype=np.int64)
    for w in range(128):
        for k in range(min(7, width)):
            if w >> k & 1:
                t[w] |= 1 << (k * field_bits)
    return t


@njit(cache=True, nogil=True)
def _search_kernel(pv, pcell, starts, tv, tcell, block_log2, radius, offs, min_gain, spread):
    # The target near a block is held as bit rows along z, so one lookup gives the hits of all
    # 2r+1 z offsets of an (x, y) offset at once; they are added to packed counters (fields of
    # field_bits bits, emptied before they can overflow) instead of one by one.
    side = (1 << block_log2) + 2 * radius
    width = 2 * radius + 1
    fbits = 64 // width
    fmask = (np.int64(1) << fbits) - 1
    wmask = (np.int64(1) << width) - 1
    chunks = (width + 6) // 7
    rows = np.zeros(side * side, dtype=np.int64)
    filled = np.empty(tv.shape[0] if tv.shape[0] > 0 else 1, dtype=np.int64)
    acc = np.zeros(width * width, dtype=np.int64)
    cnt = np.zeros((width * width, width), dtype=np.int64)
    nb = starts.shape[0] - 1
    out = np.zeros((nb, 3), dtype=np.int64)
    hits = np.zeros(offs.shape[0], dtype=np.int64)
    for k in range(nb):
        a, b = starts[k], starts[k + 1]
        cx = pv[a, 0] >> block_log2
        cy = pv[a, 1] >> block_log2
        cz = pv[a, 2] >> block_log2
        lx = (cx << block_log2) - radius
        ly = (cy << block_log2) - radius
        lz = (cz << block_log2) - radius
        nf = 0
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    nx, ny, nz = cx + dx, cy + dy, cz + dz
                    if nx < 0 or ny < 0 or nz < 0:
                        continue
                    code = (spread3(nx) << 2) | (spread3(ny) << 1) | spread3(nz)
                    i = np.searchsorted(tcell, code)
                    while i < tcell.shape[0] and tcell[i] == code:
                        qx, qy, qz = tv[i, 0] - lx, tv[i, 1] - ly, tv[i, 2] - lz
                        if 0 <= qx < side and 0 <= qy < side and 0 <= qz < side:
                            c = qx * side + qy
                            rows[c] |= np.int64(1) << qz
                            filled[nf] = c
                            nf += 1
                        i += 1
        cnt[:, :] = 0
        acc[:] = 0
        pending = 0
        for i in range(a, b):
            # block voxels sit radius or more inside the window, so x - r + ox etc. stay in it
            x0 = pv[i, 0] - lx - radius
            y0 = pv[i, 1] - ly - radius
            z0 = pv[i, 2] - lz - radius
            for ox in range(width):
                base = (x0 + ox) * side + y0
                for oy in range(width):
                    w = (rows[base + oy] >> z0) & wmask
                    inc = spread[w & 127]
                    for c in range(1, chunks):
                        inc += spread[(w >> (7 * c)) & 127] << (7 * c * fbits)
                    acc[ox * width + oy] += inc
            pending += 1
            if pending == fmask or i == b - 1:
                for m in range(width * width):
                    v = acc[m]
                    for f in range(width):
                        cnt[m, f] += (v >> (f * fbits)) & fmask
                    acc[m] = 0
                pending = 0
        for j in range(offs.shape[0]):
            hits[j] = cnt[(offs[j, 0] + radius) * width + offs[j, 1] + radius, offs[j, 2] + radius]
        best = 0
        for j in range(1, offs.shape[0]):
            if hits[j] > hits[best]:
                best = j
        if hits[best] - hits[0] >= min_gain:
            out[k, 0] = offs[best, 0]
            out[k, 1] = offs[best, 1]
            out[k, 2] = offs[best, 2]
        for f in range(nf):
            rows[filled[f]] = 0
    return out


def _check(block_log2: int, radius: int) -> None:
    if not 1 <= radius <= (1 << block_log2) or (1 << block_log2) + 2 * radius > 64:
        raise ValueError("the search radius must be 1..block edge, and block edge + twice the "
                         "radius at most 64")


def search_block_offsets(prediction: np.ndarray, target: np.ndarray, block_log2: int = BLOCK_LOG2,
                         radius: int = RADIUS, min_gain: int = MIN_GAIN) -> np.ndarray:
    """Offsets (int64 n_blocks×3, blocks in increasing Morton order of their cells) moving each
    block of `prediction` (unique voxels) onto as many `target` voxels as possible."""
    _check(block_log2, radius)
    pv, pcell = _sorted_by_block(np.asarray(prediction, dtype=np.int64).reshape(-1, 3), block_log2)
    tv, tcell = _sorted_by_block(np.asarray(target, dtype=np.int64).reshape(-1, 3), block_log2)
    if len(pv) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    starts = np.flatnonzero(np.r_[True, pcell[1:] != pcell[:-1], True]).astype(np.int64)
    fbits = 64 // (2 * radius + 1)
    return _search_kernel(pv, pcell, starts, tv, tcell, block_log2, radius,
                          offset_order(radius), min_gain, _spread_table(2 * radius + 1, fbits))


def refine_by_blocks(prediction: np.ndarray, colours: np.ndarray | None, target: np.ndarray,
                     depth: int, block_log2: int = BLOCK_LOG2, radius: int = RADIUS,
                     min_gain: int = MIN_GAIN
                     ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Block motion searched and applied: (moved prediction, its colours, offsets); the
    prediction as it is when no block moves."""
    offsets = search_block_offsets(prediction, target, block_log2, radius, min_gain)
    if offsets.any():
        prediction, colours = apply_block_motion(prediction, colours, offsets, block_log2, depth)
    return prediction, colours, offsets


def search_block_offsets_reference(prediction, target, block_log2=BLOCK_LOG2, radius=RADIUS,
                                   min_gain=MIN_GAIN) -> np.ndarray:
    """Plain numpy/Python version of search_block_offsets (same result, for the tests)."""
    _check(block_log2, radius)
    p = np.asarray(prediction, dtype=np.int64).reshape(-1, 3)
    t = {tuple(v) for v in np.asarray(target, dtype=np.int64).reshape(-1, 3).tolist()}
    cells = morton_codes(p) >> (3 * block_log2) if len(p) else np.zeros(0, np.int64)
    out = []
    for cell in np.unique(cells):
        members = p[cells == cell].tolist()
        best, best_hits, zero_hits = (0, 0, 0), -1, 0
        for o in offset_order(radius).tolist():
            h = sum((v[0] + o[0], v[1] + o[1], v[2] + o[2]) in t for v in members)
            if o == [0, 0, 0]:
                zero_hits = h
            if h > best_hits:
                best, best_hits = tuple(o), h
        out.append(best if best_hits - zero_hits >= min_gain else (0, 0, 0))
    return np.array(out, dtype=np.int64).reshape(-1, 3)

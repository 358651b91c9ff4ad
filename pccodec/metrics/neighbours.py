"""Nearest neighbours with pc_error's tie rule (`--averageNormals=1`, its default).

For a point x, pc_error asks nanoflann for its 10 nearest points of the other cloud, and for 5 more
(up to 30) as long as the last of them is exactly as near as the first. The *equidistant
neighbours* are the nearest one and those after it whose squared distance differs from the one
before by less than 1e-8; D2 and colour average over them. Its derivation of normals for the
decoded cloud uses the neighbours at exactly the nearest distance (first asking for 5, then 10, …,
30). Both sets come from one candidate list per point: every point of the other cloud within
30 × 1e-8 of the nearest squared distance, sorted by (distance, index).

Distances are computed as pc_error does: coordinate differences in float32, their squares summed in
float64. The search is a uniform grid walked in rings of cells around the query until no unvisited
cell can hold a candidate; its result does not depend on the grid, only on the distances. Where more
points tie with the last neighbour than pc_error's query holds (more than 30 duplicates at the
nearest distance, with `--dropdups=0`), the ones kept are those nanoflann's search meets first:
such points are settled again with nanoflann's tree (nanoflann_order.py).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .nanoflann_order import build_tree, pc_error_rows

MAX_NEIGHBOURS = 30         # pc_error's num_results_max
FIRST_ASK = 10              # findMetric's first query
STEP = 5                    # num_results_incr
SIMILAR = 1e-8              # pc_error's similarPointThreshold on squared distances
MARGIN = MAX_NEIGHBOURS * SIMILAR   # a chain of near-equal distances ends within this
CELLS_PER_POINT = 8         # grid size: about this many cells per point of the searched cloud
                            # (fastest on loot frames; 32 bytes per point)
_CHUNKS = 64                # rows are searched in this many independent chunks (threads)
_SEARCH_LOCK = threading.Lock()


@dataclass
class Neighbours:
    """Equidistant neighbours in Y of every point of X, as a CSR list sorted by distance."""

    ptr: np.ndarray         # N+1 int64: row i is idx[ptr[i]:ptr[i+1]]
    idx: np.ndarray         # int64 indices into Y, nearest first
    exact: np.ndarray       # N int64: how many leading entries are at exactly the nearest distance
    d2: np.ndarray          # N float64: squared distance to the nearest point
    unmatched: int = 0      # rows cut inside a tie that nanoflann's order could not settle

    @property
    def nearest(self) -> np.ndarray:
        return self.idx[self.ptr[:-1]]

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.ptr)


def squared_distances(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Squared distances of paired rows, pc_error's way: float32 differences, float64 sum."""
    diff = (x.astype(np.float32) - y.astype(np.float32)).astype(np.float64)
    diff *= diff
    return diff[..., 0] + diff[..., 1] + diff[..., 2]


def equidistant_neighbours(x: np.ndarray, y: np.ndarray) -> Neighbours:
    """pc_error's equidistant nearest neighbours in Y of every point of X (see module doc)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    lo, h, dims = _grid_shape(y)
    # One search at a time: it uses every core, and numba's workqueue threading layer aborts
    # when two threads launch parallel kernels at once.
    with _SEARCH_LOCK:
        start, order, ys = grid_cells(y, lo, h, dims)
        counts, exact, near, tied, first = neighbour_rows(x, ys, lo, h, dims, start, order,
                                                          np.arange(x.shape[0]), FIRST_ASK)
        long_rows = np.flatnonzero(counts > FIRST_ASK)
        if long_rows.shape[0]:
            rest = neighbour_rows(x, ys, lo, h, dims, start, order, long_rows,
                                  MAX_NEIGHBOURS)[-1]
    tied_rows = np.flatnonzero(tied)
    short_rows = 0
    if tied_rows.shape[0]:
        # More points tie with the last neighbour than pc_error asks for: take nanoflann's.
        y32 = y.astype(np.float32)
        found, nf_idx, _ = pc_error_rows(build_tree(y32), y32, x.astype(np.float32), tied_rows)
        # Where nanoflann's search comes up short (coordinates so far apart that its float
        # bounds overflow; pc_error then warns that neighbours could not be found) the rows keep
        # the lowest indices, and the caller is told how many.
        full = found >= counts[tied_rows]
        short_rows = int((~full).sum())
        tied_rows, nf_idx = tied_rows[full], nf_idx[full]
        first[tied_rows] = nf_idx[:, :FIRST_ASK]
        long_tied = counts[tied_rows] > FIRST_ASK
        rest[np.searchsorted(long_rows, tied_rows[long_tied])] = nf_idx[long_tied]
    ptr = np.zeros(x.shape[0] + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    head = np.minimum(counts, FIRST_ASK)
    idx = first[np.arange(FIRST_ASK)[None, :] < head[:, None]].astype(np.int64)   # row by row
    if long_rows.shape[0]:
        tail = counts[long_rows] - FIRST_ASK
        more = rest[:, FIRST_ASK:][np.arange(MAX_NEIGHBOURS - FIRST_ASK)[None, :] < tail[:, None]]
        idx = np.insert(idx, np.repeat(np.cumsum(head)[long_rows], tail), more)
    return Neighbours(ptr, idx, exact, near, short_rows)


def _grid_shape(y: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Origin, cell size and cells per axis of a grid with about CELLS_PER_POINT cells per point
    over Y's bounding box (flat boxes count as a thousandth of their largest side)."""
    lo = y.min(axis=0)
    ext = y.max(axis=0) - lo
    side = max(float(ext.max()), 1e-30)
    h = (float(np.prod(np.maximum(ext, side * 1e-3))) / (CELLS_PER_POINT * y.shape[0])) ** (1 / 3)
    h = max(h, side * 2.0 ** -20)   # at most 2^20 cells per axis
    while True:
        dims = (ext // h).astype(np.int64) + 1
        if int(np.prod(dims)) <= 4 * CELLS_PER_POINT * y.shape[0] + 64:
            return lo, h, dims
        h *= 1.25


@njit(cache=True, nogil=True)
def _cell(v: float, lo: float, h: float) -> int:
    c = math.floor((v - lo) / h)
    return int(min(max(c, -2.0 ** 40), 2.0 ** 40))


@njit(cache=True, nogil=True)
def grid_cells(y: np.ndarray, lo: np.ndarray, h: float, dims: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Counting sort of Y into the grid's cells: cell c holds the points order[start[c]:
    start[c+1]] (in index order), whose float32 coordinates are ys[start[c]:start[c+1]]."""
    ncell = dims[0] * dims[1] * dims[2]
    cell = np.empty(y.shape[0], dtype=np.int64)
    start = np.zeros(ncell + 1, dtype=np.int32)
    for j in range(y.shape[0]):
        c0 = min(_cell(y[j, 0], lo[0], h), dims[0] - 1)
        c1 = min(_cell(y[j, 1], lo[1], h), dims[1] - 1)
        c2 = min(_cell(y[j, 2], lo[2], h), dims[2] - 1)
        cell[j] = (c0 * dims[1] + c1) * dims[2] + c2
        start[cell[j] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(y.shape[0], dtype=np.int64)
    for j in range(y.shape[0]):
        order[fill[cell[j]]] = j
        fill[cell[j]] += 1
    ys = np.empty((y.shape[0], 3), dtype=np.float32)
    for p in range(y.shape[0]):
        for a in range(3):
            ys[p, a] = np.float32(y[order[p], a])
    return start, order, ys


@njit(cache=True, nogil=True, parallel=True)
def neighbour_rows(x: np.ndarray, ys: np.ndarray, lo: np.ndarray, h: float, dims: np.ndarray,
                   start: np.ndarray, order: np.ndarray, rows: np.ndarray, keep: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For each x[rows[i]]: its number of equidistant neighbours in Y (pc_error's chain within its
    query size), how many of them are at exactly the nearest distance, that squared distance,
    whether more points tie with the last of them (then which ones pc_error takes is
    nanoflann's choice), and the first `keep` of them by (distance, index) (len(y) pads).
    Kernel of `neighbour_rows_reference`."""
    m = rows.shape[0]
    ny = ys.shape[0]
    counts = np.zeros(m, dtype=np.int64)
    exact = np.zeros(m, dtype=np.int64)
    near = np.full(m, np.inf)
    tied = np.zeros(m, dtype=np.bool_)
    first = np.full((m, keep), ny, dtype=np.int32)
    for chunk in prange(_CHUNKS):
        bd = np.empty(64)
        bi = np.empty(64, dtype=np.int64)
        for i in range(m * chunk // _CHUNKS, m * (chunk + 1) // _CHUNKS):
            q = x[rows[i]]
            nb, best, bd, bi = _candidates(q, ys, lo, h, dims, start, order, bd, bi)
            c, e = _chain(bd, bi, nb)
            counts[i], exact[i], near[i] = c, e, best
            tied[i] = c < nb and bd[c - 1] == bd[c]
            for k in range(min(c, keep)):
                first[i, k] = bi[k]
    return counts, exact, near, tied, first


@njit(cache=True, nogil=True)
def _candidates(q, ys, lo, h, dims, start, order, bd, bi):
    """Every point of Y within MARGIN of q's nearest squared distance, in bd/bi[:nb] (grown as
    needed), unsorted; returns (nb, nearest squared distance, bd, bi)."""
    qf = np.empty(3, dtype=np.float32)
    cq = np.empty(3, dtype=np.int64)
    r0 = 0
    for a in range(3):
        qf[a] = np.float32(q[a])
        # a query outside the grid starts from the layer of cells just outside it, so that far
        # queries take as few rings as near ones
        cq[a] = min(max(_cell(q[a], lo[a], h), -1), dims[a])
        r0 = max(r0, -cq[a], cq[a] - (dims[a] - 1))
    best = np.inf
    nb = 0
    r = r0
    while True:
        for c0 in range(max(cq[0] - r, 0), min(cq[0] + r, dims[0] - 1) + 1):
            edge0 = c0 == cq[0] - r or c0 == cq[0] + r
            for c1 in range(max(cq[1] - r, 0), min(cq[1] + r, dims[1] - 1) + 1):
                edge1 = edge0 or c1 == cq[1] - r or c1 == cq[1] + r
                if edge1:       # on the ring's walls: the whole z range
                    z0, z1, zstep = max(cq[2] - r, 0), min(cq[2] + r, dims[2] - 1), 1
                else:           # inside them: only the two z faces
                    z0, z1, zstep = cq[2] - r, cq[2] + r, 2 * r
                for c2 in range(z0, z1 + 1, zstep):
                    if c2 < 0 or c2 >= dims[2]:
                        continue
                    cell = (c0 * dims[1] + c1) * dims[2] + c2
                    if start[cell] == start[cell + 1]:
                        continue
                    # skip cells whose box is farther than any candidate can be
                    if _gap(q, lo, h, c0, c1, c2) * (1 - 1e-6) > best + MARGIN:
                        continue
                    for p in range(start[cell], start[cell + 1]):
                        j = order[p]
                        s = 0.0
                        for a in range(3):
                            e = np.float64(qf[a] - ys[p, a])
                            s += e * e
                        if s > best + MARGIN:
                            continue
                        if s < best:
                            best = s
                            kept = 0
                            for t in range(nb):          # drop those now too far
                                if bd[t] <= best + MARGIN:
                                    bd[kept] = bd[t]
                                    bi[kept] = bi[t]
                                    kept += 1
                            nb = kept
                        if nb == bd.shape[0]:
                            bd2 = np.empty(2 * nb)
                            bi2 = np.empty(2 * nb, dtype=np.int64)
                            bd2[:nb] = bd
                            bi2[:nb] = bi
                            bd, bi = bd2, bi2
                        bd[nb] = s
                        bi[nb] = j
                        nb += 1
        # Distance from q to the nearest unvisited cell that can hold points.
        bound = np.inf
        for a in range(3):
            if cq[a] - r > 0:
                bound = min(bound, q[a] - (lo[a] + (cq[a] - r) * h))
            if cq[a] + r < dims[a] - 1:
                bound = min(bound, lo[a] + (cq[a] + r + 1) * h - q[a])
        if bound == np.inf:
            break
        # pc_error's distance may round below the true one by a few float32 ulps: keep a margin.
        if bound > 0 and best < np.inf and bound * bound * (1 - 1e-6) > best + MARGIN:
            break
        r += 1
    return nb, best, bd, bi


@njit(cache=True, nogil=True)
def _gap(q, lo, h, c0, c1, c2):
    """Squared distance from q to the box of cell (c0, c1, c2)."""
    s = 0.0
    for a in range(3):
        c = c0 if a == 0 else (c1 if a == 1 else c2)
        g = max(lo[a] + c * h - q[a], q[a] - (lo[a] + (c + 1) * h), 0.0)
        s += g * g
    return s


@njit(cache=True, nogil=True)
def _chain(bd, bi, nb):
    """Sorts bd/bi[:nb] by (distance, index) in place; returns pc_error's count of equidistant
    neighbours and how many of them are at exactly the nearest distance."""
    if nb > 64:         # long rows (many duplicates): by index, then stably by distance
        o = np.argsort(bi[:nb], kind="mergesort")
        d_o, i_o = bd[:nb][o], bi[:nb][o]
        o = np.argsort(d_o, kind="mergesort")
        bd[:nb], bi[:nb] = d_o[o], i_o[o]
    for t in range(1, nb):                 # insertion sort: rows are short (or now sorted)
        d, j = bd[t], bi[t]
        p = t
        while p > 0 and (bd[p - 1] > d or (bd[p - 1] == d and bi[p - 1] > j)):
            bd[p] = bd[p - 1]
            bi[p] = bi[p - 1]
            p -= 1
        bd[p] = d
        bi[p] = j
    if nb == 0:
        return 0, 0
    e_n = 1
    while e_n < nb and bd[e_n] == bd[0]:
        e_n += 1
    ask = FIRST_ASK
    if e_n >= FIRST_ASK:
        ask = FIRST_ASK + STEP * ((e_n - FIRST_ASK) // STEP + 1)
    ask = min(ask, MAX_NEIGHBOURS)
    ch = 1
    while ch < nb and abs(bd[ch] - bd[ch - 1]) < SIMILAR:
        ch += 1
    c = min(ch, ask)
    return c, min(e_n, c)


def neighbour_rows_reference(x: np.ndarray, y: np.ndarray, keep: int
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                        np.ndarray]:
    """`neighbour_rows` over all rows by brute force in plain numpy (for the tests)."""
    m, ny = x.shape[0], y.shape[0]
    d = squared_distances(x[:, None, :], y[None, :, :])
    cand = np.broadcast_to(np.arange(ny), (m, ny))
    order = np.lexsort((cand, d), axis=1)     # by distance, equal distances by index
    d = np.take_along_axis(d, order, axis=1)
    cand = np.take_along_axis(cand, order, axis=1)
    n_exact = np.cumprod(d == d[:, :1], axis=1).sum(axis=1)
    # pc_error's query size: 10, then +5 while the last asked for is still at the nearest distance.
    ask = np.where(n_exact >= FIRST_ASK, FIRST_ASK + STEP * ((n_exact - FIRST_ASK) // STEP + 1),
                   FIRST_ASK)
    ask = np.minimum(ask, MAX_NEIGHBOURS)
    chain = np.ones((m, ny), dtype=bool)
    chain[:, 1:] = np.cumprod(np.abs(d[:, 1:] - d[:, :-1]) < SIMILAR, axis=1).astype(bool)
    counts = np.minimum(chain.sum(axis=1), ask)
    after = np.concatenate([d, np.full((m, 1), np.inf)], axis=1)[np.arange(m), counts]
    tied = after == d[np.arange(m), counts - 1]
    first = np.full((m, keep), ny, dtype=np.int64)
    w = min(keep, ny)
    first[:, :w] = np.where(np.arange(w)[None, :] < counts[:, None], cand[:, :w], ny)
    return counts, np.minimum(n_exact, counts), d[:, 0].copy(), tied, first

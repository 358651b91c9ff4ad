"""Nearest neighbours with pc_error's tie rule (`--averageNormals=1`, its default).

For a point x, pc_error asks nanoflann for its 10 nearest points of the other cloud, and for 5 more
(up to 30) as long as the last of them is exactly as near as the first. The *equidistant
neighbours* are the nearest one and those after it whose squared distance differs from the one
before by less than 1e-8; D2 and colour average over them. Its derivation of normals for the
decoded cloud uses the neighbours at exactly the nearest distance (first asking for 5, then 10, …,
30). Both sets are found here from one sorted candidate list per point.

Distances are computed as pc_error does: coordinate differences in float32, their squares summed in
float64. Beyond 30 equidistant points, which ones pc_error keeps depends on nanoflann's internal
order; we keep the 30 with the lowest index (documented in docs/metrics.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

MAX_NEIGHBOURS = 30         # pc_error's num_results_max
FIRST_ASK = 10              # findMetric's first query
STEP = 5                    # num_results_incr
SIMILAR = 1e-8              # pc_error's similarPointThreshold on squared distances
_CHUNK = 1 << 16
_THREADED = 4096
_GROUPS = 64                # at most this many distance bounds (queries) per direction


@dataclass
class Neighbours:
    """Equidistant neighbours in Y of every point of X, as a CSR list sorted by distance."""

    ptr: np.ndarray         # N+1 int64: row i is idx[ptr[i]:ptr[i+1]]
    idx: np.ndarray         # int64 indices into Y, nearest first
    exact: np.ndarray       # N int64: how many leading entries are at exactly the nearest distance
    d2: np.ndarray          # N float64: squared distance to the nearest point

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


def equidistant_neighbours(x: np.ndarray, y: np.ndarray, tree_y: cKDTree,
                           workers: int = -1) -> Neighbours:
    """pc_error's equidistant nearest neighbours in Y of every point of X (see module doc).

    Bounded k-d tree queries are much cheaper than open ones, so a first pass asks every point
    for its 10 nearest within a radius most points' nearest neighbour lies in (from a sample);
    of the points it leaves open, those whose second nearest is clearly farther than the first
    are settled by an open query for two, the others by a query bounded by their own nearest
    distance.
    """
    n = x.shape[0]
    batches: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    counts = np.zeros(n, dtype=np.int64)
    exact = np.zeros(n, dtype=np.int64)
    d0 = np.zeros(n)
    open_rows = _resolve(x, y, tree_y, np.arange(n), _first_bound(x, tree_y, workers), workers,
                         batches, counts, exact, d0)
    if open_rows.shape[0]:
        # Their two nearest: where the second is clearly farther, the first is all there is.
        k = min(2, y.shape[0])
        dist, cand = tree_y.query(x[open_rows], k=k, workers=workers)
        dist, cand = dist.reshape(-1, k), cand.reshape(-1, k)
        d = squared_distances(x[open_rows][:, None, :], y[cand])
        swap = (d[:, -1] < d[:, 0]) | ((d[:, -1] == d[:, 0]) & (cand[:, -1] < cand[:, 0]))
        d[swap], cand[swap], dist[swap] = d[swap, ::-1], cand[swap, ::-1], dist[swap, ::-1]
        single = np.abs(d[:, -1] - d[:, 0]) >= SIMILAR if k == 2 else np.ones(len(d), bool)
        rows = open_rows[single]
        counts[rows], exact[rows], d0[rows] = 1, 1, d[single, 0]
        batches.append((rows, np.ones(rows.shape[0], dtype=np.int64), cand[single, 0]))
        open_rows, dist = open_rows[~single], dist[~single, 0]
        for g in _bound_groups(dist):
            left = _resolve(x, y, tree_y, open_rows[g], _bound(float(dist[g].max())), workers,
                            batches, counts, exact, d0)
            if left.shape[0]:
                raise RuntimeError("a query bounded by the nearest distance missed the nearest")
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    idx = np.empty(ptr[-1], dtype=np.int64)
    for rows, c, flat in batches:
        within = np.arange(flat.shape[0]) - np.repeat(np.cumsum(c) - c, c)
        idx[np.repeat(ptr[rows], c) + within] = flat
    return Neighbours(ptr, idx, exact, d0)


def _bound(dist: float) -> float:
    """A query radius sure to hold every point a chain of near-equal distances from `dist`
    reaches, despite the tree's own rounding of distances."""
    return math.sqrt(dist * dist + MAX_NEIGHBOURS * SIMILAR) * (1 + 1e-9) + 1e-12


def _first_bound(x: np.ndarray, tree_y: cKDTree, workers: int) -> float:
    """A radius that holds the nearest neighbour of about 90 % of the points (a sample's)."""
    sample = x[:: max(1, x.shape[0] // 4096)]
    dist, _ = tree_y.query(sample, k=1, workers=workers)
    return _bound(float(np.quantile(dist, 0.9)))


def _bound_groups(dist: np.ndarray) -> list[np.ndarray]:
    """Positions in `dist` grouped by similar value (ascending), so each query gets a tight
    bound."""
    if dist.shape[0] == 0:
        return []
    uniq, inverse = np.unique(dist, return_inverse=True)
    if uniq.shape[0] > _GROUPS:    # off-grid data: quantile bins instead of exact values
        edges = np.quantile(dist, np.linspace(0, 1, _GROUPS + 1)[1:-1])
        inverse = np.searchsorted(edges, dist)
    order = np.argsort(inverse, kind="stable")
    splits = np.flatnonzero(np.diff(inverse[order])) + 1
    return [np.sort(g) for g in np.split(order, splits)]


def _resolve(x: np.ndarray, y: np.ndarray, tree_y: cKDTree, rows: np.ndarray, bound: float,
             workers: int, batches: list, counts: np.ndarray, exact: np.ndarray,
             d0: np.ndarray) -> np.ndarray:
    """Neighbours of `rows` from queries within `bound`; returns the rows it could not settle
    (nearest point outside the bound, or a chain that may reach past it)."""
    left = []

    def record(sub: np.ndarray, c: np.ndarray, e: np.ndarray, near: np.ndarray,
               cand: np.ndarray) -> None:
        counts[sub], exact[sub], d0[sub] = c, e, near
        batches.append((sub, c, cand[np.arange(cand.shape[1])[None, :] < c[:, None]]))

    for s in range(0, rows.shape[0], _CHUNK):
        part = rows[s:s + _CHUNK]
        c, e, near, cand = _ties(x[part], y, tree_y, bound, FIRST_ASK, workers)
        ok = (c > 0) & (near + MAX_NEIGHBOURS * SIMILAR < bound * bound)
        # pc_error asks for 5 more (up to 30) while the last it got is at the nearest distance
        more = ok & (e == FIRST_ASK) & (y.shape[0] > FIRST_ASK)
        done = ok & ~more
        record(part[done], c[done], e[done], near[done], cand[done])
        if more.any():
            record(part[more], *_ties(x[part[more]], y, tree_y, bound, MAX_NEIGHBOURS, workers))
        left.append(part[~ok])
    return np.concatenate(left) if left else np.zeros(0, dtype=np.int64)


def _ties(x: np.ndarray, y: np.ndarray, tree_y: cKDTree, bound: float, k: int, workers: int
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per point: equidistant and exactly-equidistant counts, nearest squared distance (inf if
    none within `bound`) and the candidates sorted, from a query for k within `bound`."""
    k = min(k, y.shape[0])
    threads = workers if x.shape[0] >= _THREADED else 1     # threads cost more on small parts
    _, cand = tree_y.query(x, k=k, distance_upper_bound=bound, workers=threads)
    cand = np.ascontiguousarray(cand.reshape(x.shape[0], k), dtype=np.int64)
    counts, exact, near = tie_rows(x, y, cand)
    return counts, exact, near, cand


@njit(cache=True, nogil=True)
def tie_rows(x: np.ndarray, y: np.ndarray, cand: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sorts each row of `cand` (indices into Y; len(y) = none) by (squared distance, index) in
    place and returns per row the number of equidistant neighbours (pc_error's chain within its
    query size; 0 if the row is empty), how many of them are at exactly the nearest distance, and
    that squared distance (inf if none). Kernel of `tie_rows_reference`."""
    m, k = cand.shape
    ny = y.shape[0]
    counts = np.empty(m, dtype=np.int64)
    exact = np.empty(m, dtype=np.int64)
    near = np.full(m, np.inf)
    d = np.empty(k)
    for r in range(m):
        n = 0
        for c in range(k):
            j = cand[r, c]
            if j >= ny:
                continue
            s = 0.0
            for a in range(3):
                e = np.float64(np.float32(x[r, a]) - np.float32(y[j, a]))
                s += e * e
            # insertion sort by (distance, index)
            p = n
            while p > 0 and (d[p - 1] > s or (d[p - 1] == s and cand[r, p - 1] > j)):
                d[p] = d[p - 1]
                cand[r, p] = cand[r, p - 1]
                p -= 1
            d[p] = s
            cand[r, p] = j
            n += 1
        for c in range(n, k):
            cand[r, c] = ny
        if n == 0:
            counts[r] = exact[r] = 0
            continue
        near[r] = d[0]
        e_n = 1
        while e_n < n and d[e_n] == d[0]:
            e_n += 1
        ask = FIRST_ASK
        if e_n >= FIRST_ASK:
            ask = FIRST_ASK + STEP * ((e_n - FIRST_ASK) // STEP + 1)
        ask = min(ask, MAX_NEIGHBOURS, k)
        ch = 1
        while ch < n and abs(d[ch] - d[ch - 1]) < SIMILAR:
            ch += 1
        counts[r] = min(ch, ask)
        exact[r] = min(e_n, counts[r])
    return counts, exact, near


def tie_rows_reference(x: np.ndarray, y: np.ndarray, cand: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`tie_rows` in plain numpy (for the tests): same in-place sort, same counts."""
    m, k = cand.shape
    valid = cand < y.shape[0]
    d = np.full(cand.shape, np.inf)
    d[valid] = squared_distances(np.repeat(x, valid.sum(axis=1), axis=0), y[cand[valid]])
    order = np.lexsort((cand, d), axis=1)     # by distance, equal distances by index
    d = np.take_along_axis(d, order, axis=1)
    cand[:] = np.take_along_axis(cand, order, axis=1)
    cand[~np.isfinite(d)] = y.shape[0]
    n_exact = np.cumprod(d == d[:, :1], axis=1).sum(axis=1)
    # pc_error's query size: 10, then +5 while the last asked for is still at the nearest distance.
    ask = np.where(n_exact >= FIRST_ASK, FIRST_ASK + STEP * ((n_exact - FIRST_ASK) // STEP + 1),
                   FIRST_ASK)
    ask = np.minimum(np.minimum(ask, MAX_NEIGHBOURS), k)
    chain = np.ones((m, k), dtype=bool)
    with np.errstate(invalid="ignore"):          # inf − inf past the last candidate
        chain[:, 1:] = np.cumprod(np.abs(d[:, 1:] - d[:, :-1]) < SIMILAR, axis=1).astype(bool)
    empty = ~np.isfinite(d[:, 0])
    counts = np.where(empty, 0, np.minimum(chain.sum(axis=1), ask))
    return counts, np.where(empty, 0, np.minimum(n_exact, counts)), d[:, 0].copy()

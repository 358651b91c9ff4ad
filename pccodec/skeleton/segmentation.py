"""Geodesic level-set (Reeb graph) segmentation of a body point cloud (encoder side).

Points are joined to their k nearest neighbours; pieces split off by holes are bridged to the
nearest piece so that a real capture with gaps still forms one graph. Geodesic distance from a
root point is cut into level sets of fixed width; each connected part of a level set is a patch
(a Reeb-graph node); patches touching across neighbouring level sets are adjacent. On a standing
body with the root on top of the head, patches are rings around the limbs and the torso, and the
graph branches where the arms and the legs leave the torso. Works on bare points: no mesh needed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree


@dataclass
class PatchGraph:
    """Patches of a level-set segmentation and their adjacency."""

    labels: np.ndarray      # per point: its patch
    centroid: np.ndarray    # per patch: mean position (P×3)
    size: np.ndarray        # per patch: number of points
    level: np.ndarray       # per patch: level-set index
    dist: np.ndarray        # per patch: mean geodesic distance from the root
    edges: np.ndarray       # E×2 adjacent patch pairs (i < j)
    root: int               # patch holding the root point


def knn_graph(points: np.ndarray, k: int, max_edge: float, max_normal_cos: float = 0.6,
              ) -> csr_matrix:
    """Symmetric k-nearest-neighbour graph weighted by length.

    Dropped: links longer than `max_edge`, and links that leave the surface at both ends
    (|cos| to both local normals above `max_normal_cos`): those cross the gap between two
    surfaces facing each other, an arm hanging beside the torso. Disconnected pieces (holes in
    a capture, a floating hand) are then bridged: each piece is joined to the rest by its
    single shortest link, so geodesics exist everywhere.
    """
    n = len(points)
    tree = cKDTree(points)
    kk = min(k + 1, n)
    d, j = tree.query(points, k=kk)
    normals = _normals(points, j)
    i = np.repeat(np.arange(n), kk - 1)
    d, j = d[:, 1:].ravel(), j[:, 1:].ravel()
    e = (points[j] - points[i]) / np.maximum(d, 1e-12)[:, None]
    across = (np.abs(np.sum(e * normals[i], axis=1)) > max_normal_cos) & \
        (np.abs(np.sum(e * normals[j], axis=1)) > max_normal_cos)
    keep = (d <= max_edge) & (d > 0) & ~across
    g = coo_matrix((d[keep], (i[keep], j[keep])), shape=(n, n)).tocsr()
    g = g.maximum(g.T)
    ncomp, lab = connected_components(g, directed=False)
    if ncomp > 1:
        g = _bridge(points, g, ncomp, lab)
    return g


def _normals(points: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """Unit normal per point: the least-spread direction of it and its neighbours."""
    q = points[nbr] - points[nbr].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", q, q)
    return np.linalg.eigh(cov)[1][:, :, 0]


def _bridge(points: np.ndarray, g: csr_matrix, ncomp: int, lab: np.ndarray) -> csr_matrix:
    # Greedy: repeatedly attach the piece nearest to the growing main piece (largest first).
    sizes = np.bincount(lab, minlength=ncomp)
    main = lab == int(np.argmax(sizes))
    rows, cols, vals = [], [], []
    for _ in range(ncomp - 1):
        tree = cKDTree(points[main])
        others = np.flatnonzero(~main)
        d, j = tree.query(points[others])
        best = int(np.argmin(d))
        a, b = int(others[best]), int(np.flatnonzero(main)[j[best]])
        rows += [a, b]
        cols += [b, a]
        vals += [max(float(d[best]), 1e-9)] * 2
        main |= lab == lab[a]
    extra = coo_matrix((vals, (rows, cols)), shape=g.shape).tocsr()
    return (g + extra).tocsr()


def geodesic(g: csr_matrix, source: int) -> np.ndarray:
    """Shortest-path distance along the graph from point `source` to every point."""
    return dijkstra(g, directed=False, indices=source)


def level_set_patches(points: np.ndarray, g: csr_matrix, dist: np.ndarray, width: float,
                      root: int) -> PatchGraph:
    """Cut geodesic distance into levels of `width`; connected parts of a level are patches."""
    level = np.floor(dist / width).astype(np.int64)
    coo = g.tocoo()
    same = level[coo.row] == level[coo.col]
    n = len(points)
    inner = coo_matrix((np.ones(int(same.sum())), (coo.row[same], coo.col[same])), shape=(n, n))
    npatch, lab = connected_components(inner, directed=False)
    size = np.bincount(lab, minlength=npatch)
    centroid = np.stack([np.bincount(lab, weights=points[:, d], minlength=npatch)
                         for d in range(3)], axis=1) / size[:, None]
    pdist = np.bincount(lab, weights=dist, minlength=npatch) / size
    plevel = np.zeros(npatch, dtype=np.int64)
    plevel[lab] = level
    a, b = lab[coo.row[~same]], lab[coo.col[~same]]
    pairs = np.unique(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1), axis=0)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    return PatchGraph(lab, centroid, size, plevel, pdist, pairs, int(lab[root]))

"""Normals for point-to-plane (D2): estimated on the original, carried over to the decoded cloud.

Estimation: the normal of a point is the eigenvector of the smallest eigenvalue of the covariance
of its 12 nearest neighbours (the point itself included), the usual PCA normal and the setting the
anchors' reference normals were made with. PCA gives no orientation; for results that do not depend
on the LAPACK build, each normal is signed so that its largest component is positive.

Transfer: pc_error needs normals on the decoded cloud B for the A→B direction and derives them from
the original's (`transfer_normals`, its scaleNormals with the default `--averageNormals=1`).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .neighbours import Neighbours

NORMAL_NEIGHBOURS = 12
_CHUNK = 1 << 15


def estimate_normals(positions: np.ndarray, k: int = NORMAL_NEIGHBOURS,
                     tree: cKDTree | None = None, workers: int = -1) -> np.ndarray:
    """Unit PCA normals (N×3 float64) from the k nearest neighbours of each point."""
    pos = np.asarray(positions, dtype=np.float64)
    n = pos.shape[0]
    k = min(k, n)
    tree = cKDTree(pos) if tree is None else tree
    coords = [np.ascontiguousarray(pos[:, c]) for c in range(3)]
    out = np.empty((n, 3))
    for s in range(0, n, _CHUNK):      # chunks bound the k-neighbour temporaries
        e = min(n, s + _CHUNK)
        _, idx = tree.query(pos[s:e], k=k, workers=workers)
        xyz = [c[idx.reshape(e - s, k)] for c in coords]
        for c in xyz:
            c -= c.mean(axis=1, keepdims=True)
        cov = np.empty((e - s, 3, 3))
        for i in range(3):
            for j in range(i, 3):
                cov[:, i, j] = cov[:, j, i] = np.einsum("nk,nk->n", xyz[i], xyz[j])
        _, vec = np.linalg.eigh(cov)       # eigenvalues ascending: column 0 is the normal
        out[s:e] = vec[:, :, 0]
    big = np.argmax(np.abs(out), axis=1)
    out *= np.where(out[np.arange(n), big] < 0, -1.0, 1.0)[:, None]
    return out


def transfer_normals(normals_a: np.ndarray, a_to_b: Neighbours, b_to_a: Neighbours
                     ) -> np.ndarray:
    """Normals for cloud B from A's, pc_error's scaleNormals with `--averageNormals=1`.

    Every point of A adds its normal to each point of B at exactly its nearest distance; a point of
    B gets the mean of what it received, or, if it received nothing, the mean of the normals of
    the points of A at exactly its own nearest distance. As in pc_error the sums are float32, in
    A's order, and neither re-oriented nor rescaled (differently signed normals partly cancel).
    """
    na = np.asarray(normals_a, dtype=np.float32)
    nb = b_to_a.ptr.shape[0] - 1
    rows = np.repeat(np.arange(na.shape[0]), a_to_b.counts)
    first = _leading(a_to_b)
    out = np.zeros((nb, 3), dtype=np.float32)
    np.add.at(out, a_to_b.idx[first], na[rows[first]])
    count = np.bincount(a_to_b.idx[first], minlength=nb)
    chosen = count > 0
    out[chosen] /= count[chosen].astype(np.float32)[:, None]
    rest = np.flatnonzero(~chosen)
    if rest.shape[0]:
        sel = _leading(b_to_a)
        rows_b = np.repeat(np.arange(nb), b_to_a.counts)[sel]
        use = ~chosen[rows_b]
        acc = np.zeros((nb, 3), dtype=np.float32)
        np.add.at(acc, rows_b[use], na[b_to_a.idx[sel][use]])
        out[rest] = acc[rest] / b_to_a.exact[rest].astype(np.float32)[:, None]
    return out


def _leading(nb: Neighbours) -> np.ndarray:
    """Mask of the CSR entries at exactly the nearest distance (the first `exact` of each row)."""
    pos = np.arange(nb.idx.shape[0]) - np.repeat(nb.ptr[:-1], nb.counts)
    return pos < np.repeat(nb.exact, nb.counts)

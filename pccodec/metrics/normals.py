"""Normals for point-to-plane (D2): estimated on the original, carried over to the decoded cloud.

Estimation: the normal of a point is the eigenvector of the smallest eigenvalue of the covariance
of its 12 nearest neighbours (the point itself included), the usual PCA normal and the setting the
anchors' reference normals were made with. PCA gives no orientation; for results that do not depend
on the LAPACK build, each normal is signed so that its largest component is positive.

Transfer: pc_error needs normals on the decoded cloud B for the A→B direction and derives them from
the original's: a point of B gets the mean of the normals of the points of A whose nearest point
it is; a point of B that no point of A chose takes the normal of its own nearest point in A.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

NORMAL_NEIGHBOURS = 12
_CHUNK = 1 << 17


def estimate_normals(positions: np.ndarray, k: int = NORMAL_NEIGHBOURS,
                     tree: cKDTree | None = None, workers: int = -1) -> np.ndarray:
    """Unit PCA normals (N×3 float64) from the k nearest neighbours of each point."""
    pos = np.asarray(positions, dtype=np.float64)
    n = pos.shape[0]
    k = min(k, n)
    tree = cKDTree(pos) if tree is None else tree
    _, idx = tree.query(pos, k=k, workers=workers)
    idx = idx.reshape(n, k)
    coords = [np.ascontiguousarray(pos[:, c]) for c in range(3)]
    out = np.empty((n, 3))
    for s in range(0, n, _CHUNK):      # chunks bound the k-neighbour temporaries
        e = min(n, s + _CHUNK)
        xyz = [c[idx[s:e]] for c in coords]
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


def transfer_normals(normals_a: np.ndarray, nearest_in_b: np.ndarray,
                     nearest_in_a: np.ndarray) -> np.ndarray:
    """Normals for cloud B from A's normals, pc_error's derivation for the reconstructed cloud.

    `nearest_in_b[i]` is the nearest point of B to A[i]; `nearest_in_a[j]` the nearest of A to B[j].
    As in pc_error the contributions are averaged as they are, neither re-oriented nor rescaled to
    unit length, so differently signed normals partly cancel; this only matters when the A→B
    direction is the worse one.
    """
    nb = nearest_in_a.shape[0]
    out = normals_a[nearest_in_a].copy()
    count = np.bincount(nearest_in_b, minlength=nb)
    chosen = count > 0
    for c in range(3):
        total = np.bincount(nearest_in_b, weights=normals_a[:, c], minlength=nb)
        out[chosen, c] = total[chosen] / count[chosen]
    return out

"""Normals for point-to-plane (D2): estimated on the original, carried over to the decoded cloud.

Estimation: the normal of a point is the eigenvector of the smallest eigenvalue of the covariance
of its 12 nearest neighbours (the point itself included), the usual PCA normal and the setting the
anchors' reference normals were made with. Its sign is arbitrary; D2 squares the projection.

Transfer: pc_error needs normals on the decoded cloud B for the A→B direction and derives them from
the original's: every point of A adds its normal to its nearest point in B; a point of B that no
point of A chose takes the normal of its own nearest point in A.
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
    out = np.empty((n, 3))
    for s in range(0, n, _CHUNK):
        e = min(n, s + _CHUNK)
        _, idx = tree.query(pos[s:e], k=k, workers=workers)
        nb = pos[idx.reshape(e - s, k)]
        nb -= nb.mean(axis=1, keepdims=True)
        x, y, z = nb[..., 0], nb[..., 1], nb[..., 2]
        cov = np.empty((e - s, 3, 3))
        cov[:, 0, 0] = (x * x).sum(1)
        cov[:, 1, 1] = (y * y).sum(1)
        cov[:, 2, 2] = (z * z).sum(1)
        cov[:, 0, 1] = cov[:, 1, 0] = (x * y).sum(1)
        cov[:, 0, 2] = cov[:, 2, 0] = (x * z).sum(1)
        cov[:, 1, 2] = cov[:, 2, 1] = (y * z).sum(1)
        _, vec = np.linalg.eigh(cov)       # eigenvalues ascending: column 0 is the normal
        out[s:e] = vec[:, :, 0]
    return out


def transfer_normals(normals_a: np.ndarray, nearest_in_b: np.ndarray,
                     nearest_in_a: np.ndarray) -> np.ndarray:
    """Normals for cloud B from A's normals (pc_error's derivation for the reconstructed cloud).

    `nearest_in_b[i]` is the nearest point of B to A[i]; `nearest_in_a[j]` the nearest of A to B[j].
    Contributions are flipped to agree with the normal B[j] would take by itself before they are
    summed, so unoriented PCA normals do not cancel; the sum is then scaled to unit length.
    """
    nb_count = nearest_in_a.shape[0]
    own = normals_a[nearest_in_a]                      # each B point's fallback normal
    sign = np.where(np.einsum("ij,ij->i", normals_a, own[nearest_in_b]) < 0, -1.0, 1.0)
    contrib = normals_a * sign[:, None]
    acc = np.stack([np.bincount(nearest_in_b, weights=contrib[:, c], minlength=nb_count)
                    for c in range(3)], axis=1)
    length = np.linalg.norm(acc, axis=1)
    chosen = length > 0
    out = own.copy()
    out[chosen] = acc[chosen] / length[chosen, None]
    return out

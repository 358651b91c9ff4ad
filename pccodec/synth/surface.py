"""Capture-like sampling of a triangle mesh: area-weighted points, voxelisation, noise."""
from __future__ import annotations

import numpy as np

from ..errors import InputError

MAX_SAMPLES = 20_000_000      # ~2 GB of working arrays per frame


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of every triangle."""
    v = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


def sample_triangles(rng: np.random.Generator, areas: np.ndarray, n: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """n uniform surface samples: triangle indices (n) and barycentric weights (n×3)."""
    if not 0 < n <= MAX_SAMPLES:
        raise InputError(f"asked for {n} surface samples per frame (1..{MAX_SAMPLES}); "
                         f"lower the density or the grid bits")
    counts = rng.multinomial(n, areas / areas.sum())
    tri = np.repeat(np.arange(len(areas)), counts)
    # Fold the unit square onto the triangle: uniform over its area.
    u = rng.random((n, 2))
    flip = u.sum(axis=1) > 1.0
    u[flip] = 1.0 - u[flip]
    bary = np.column_stack([1.0 - u[:, 0] - u[:, 1], u[:, 0], u[:, 1]])
    return tri, bary


def front_back(vertices: np.ndarray, faces: np.ndarray, point: np.ndarray
               ) -> tuple[float, float]:
    """Distances from `point` (inside the mesh) to the surface straight behind it and straight in
    front of it along z, the facing axis of both characters' rest poses: where the line through
    `point` parallel to z crosses the nearest triangle on either side."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    e1, e2, r = b[:, :2] - a[:, :2], c[:, :2] - a[:, :2], point[:2] - a[:, :2]
    det = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    flat = np.abs(det) < 1e-15            # triangles seen edge-on along z
    det = np.where(flat, 1.0, det)
    u = (r[:, 0] * e2[:, 1] - e2[:, 0] * r[:, 1]) / det
    v = (e1[:, 0] * r[:, 1] - r[:, 0] * e1[:, 1]) / det
    hit = ~flat & (u >= 0) & (v >= 0) & (u + v <= 1)
    z = (a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2]))[hit] - point[2]
    if not (np.any(z < 0) and np.any(z > 0)):
        raise InputError(f"point {np.round(point, 3).tolist()} is not inside the mesh along z")
    return float(-z[z < 0].max()), float(z[z > 0].min())


def interpolate(values: np.ndarray, faces: np.ndarray, tri: np.ndarray, bary: np.ndarray
                ) -> np.ndarray:
    """Per-vertex values (V×C) at barycentric points of triangles `tri`."""
    f = faces[tri]
    return (values[f[:, 0]] * bary[:, 0:1] + values[f[:, 1]] * bary[:, 1:2]
            + values[f[:, 2]] * bary[:, 2:3])


def voxelise(points: np.ndarray, scale: float, offset: np.ndarray, bits: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """Round `points * scale + offset` to the 2^bits grid and keep one point per voxel.

    Returns int32 voxel coordinates sorted by (x, y, z) and, per voxel, the index of the first
    point that fell in it (its colour becomes the voxel's colour, like a point-sampled texture).
    Points outside the grid are an error: the caller fits the grid.
    """
    q = np.floor(points * scale + offset + 0.5).astype(np.int64)
    side = 1 << bits
    if q.size and (q.min() < 0 or q.max() >= side):
        raise InputError(f"a sample falls outside the {side}^3 grid")
    key = (q[:, 0] << (2 * bits)) | (q[:, 1] << bits) | q[:, 2]
    uniq, first = np.unique(key, return_index=True)
    out = np.column_stack([uniq >> (2 * bits), (uniq >> bits) & (side - 1), uniq & (side - 1)])
    return out.astype(np.int32), first

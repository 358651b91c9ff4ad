"""Normalise a frame (up axis, scale, centre) and downsample it on a grid (encoder side).

The normalised frame has the body's up direction on +y, the feet on y = 0, the horizontal
centroid at x = z = 0, and one unit = the body height (the paper's "unit box"). A sequence keeps
one rotation and one scale for all its frames so that distances are comparable frame to frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

AXES = {"x": 0, "y": 1, "z": 2}
# Below this many points a frame cannot carry a body.
MIN_POINTS = 50


@dataclass
class Normalisation:
    """Maps input coordinates to normalised ones: q = (p @ rotation.T - offset) / scale."""

    rotation: np.ndarray   # 3×3, rows = normalised axes expressed in input coordinates
    offset: np.ndarray     # 3, in rotated input units
    scale: float           # input units per normalised unit (the body height)

    def forward(self, p: np.ndarray) -> np.ndarray:
        return (rotate(p, self.rotation) - self.offset) / self.scale

    def inverse(self, q: np.ndarray) -> np.ndarray:
        return rotate(np.asarray(q, dtype=np.float64) * self.scale + self.offset, self.rotation.T)


def rotate(p: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """p @ rot.T for any ...×3 array, without BLAS: a 780k×3 product through a threaded BLAS
    is slow when the cores are busy, three scaled column sums are not."""
    p = np.asarray(p, dtype=np.float64)
    return p[..., 0:1] * rot[:, 0] + p[..., 1:2] * rot[:, 1] + p[..., 2:3] * rot[:, 2]


def check_points(points: np.ndarray, what: str = "frame") -> np.ndarray:
    """Validate an N×3 finite array; InputError otherwise."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: positions are not numeric") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{what}: positions must be N×3, found shape {p.shape}")
    if len(p) < MIN_POINTS:
        raise InputError(f"{what}: {len(p)} points, need at least {MIN_POINTS} for a body")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{what}: positions contain NaN or infinity")
    return p


def principal_axes(clouds: list[np.ndarray], per_cloud: int = 20000) -> np.ndarray:
    """Principal axes (rows, largest spread first) of the clouds pooled, each centred on its
    own centroid so that travel between frames does not count as spread."""
    subs = []
    for c in clouds:
        c = np.asarray(c, dtype=np.float64)
        s = c[:: max(1, len(c) // per_cloud)]
        subs.append(s - s.mean(axis=0))
    pooled = np.concatenate(subs)
    w, vec = np.linalg.eigh(pooled.T @ pooled)
    return vec[:, ::-1].T


def up_vector(points: np.ndarray, up_axis: str | None) -> np.ndarray:
    """Unit up vector in input coordinates.

    `up_axis` is "x", "y", "z", optionally signed ("-z"). None detects it: the principal axis
    of largest spread (a standing person is taller than wide), pointing to the end whose
    extreme slice is narrower (a head is narrower than two feet apart), snapped to the
    nearest coordinate axis when within 20 degrees of it. Poses that are wider than tall, or
    feet close together, can fool the sign: pass `up_axis` when it is known.
    """
    if up_axis is not None:
        s = up_axis.strip().lower()
        sign = -1.0 if s.startswith("-") else 1.0
        s = s.lstrip("+-")
        if s not in AXES:
            raise InputError(f"up axis must be x, y or z (optionally signed), found {up_axis!r}")
        v = np.zeros(3)
        v[AXES[s]] = sign
        return v
    c = points - points.mean(axis=0)
    sub = c[:: max(1, len(c) // 20000)]
    w, vec = np.linalg.eigh(sub.T @ sub)
    u = vec[:, 2]
    h = sub @ u
    lo, hi = np.quantile(h, [0.05, 0.95])

    def spread(mask: np.ndarray) -> float:
        q = sub[mask] - np.outer(h[mask], u)
        return float(np.sqrt(np.sum(np.var(q, axis=0)))) if mask.sum() > 3 else 0.0

    u = u if spread(h >= hi) <= spread(h <= lo) else -u
    # Captures are nearly always axis-aligned: snap to the nearest axis within 20 degrees,
    # so that noise in the principal axis does not tilt every frame differently.
    k = int(np.argmax(np.abs(u)))
    if abs(u[k]) >= np.cos(np.radians(20)):
        u = np.sign(u[k]) * np.eye(3)[k]
    return u


def make_normalisation(points: np.ndarray, up: np.ndarray, scale: float | None = None,
                       ) -> Normalisation:
    """Rotation putting `up` on +y, then feet on y=0, horizontal centroid at 0, height 1."""
    up = up / np.linalg.norm(up)
    # Keep the input axes where possible: x' = the input axis least aligned with up,
    # made horizontal (so a y-up input keeps its x and z).
    ref = np.eye(3)[int(np.argmin(np.abs(up)))]
    ex = ref - up * (ref @ up)
    ex /= np.linalg.norm(ex)
    ez = np.cross(ex, up)
    rot = np.stack([ex, up, ez])
    r = rotate(points, rot)
    height = float(r[:, 1].max() - r[:, 1].min())
    if scale is None:
        if height <= 0:
            raise InputError("frame has zero height")
        scale = height
    offset = np.array([r[:, 0].mean(), r[:, 1].min(), r[:, 2].mean()])
    return Normalisation(rot, offset, float(scale))


def voxel_downsample(q: np.ndarray, grid: float) -> np.ndarray:
    """Centroids of the points in each occupied grid cell (cell size `grid`)."""
    key = np.floor(q / grid).astype(np.int64)
    key -= key.min(axis=0)
    span = key.max(axis=0) + 1
    if np.prod(span.astype(np.float64)) > 2.0 ** 62:
        raise InputError("frame extent too large for the downsampling grid")
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]
    _, inv, cnt = np.unique(flat, return_inverse=True, return_counts=True)
    out = np.empty((len(cnt), 3))
    for d in range(3):
        out[:, d] = np.bincount(inv, weights=q[:, d]) / cnt
    return out

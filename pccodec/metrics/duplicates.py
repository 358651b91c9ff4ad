"""Merging points that share a position, like pc_error's `--dropdups=2`.

pc_error can keep duplicate points (0), drop all but one (1) or merge them and average their
colours (2). The anchors use 2, so we do the same before any search: each distinct position
appears once, with the mean colour of the points that sat there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Merged:
    """A cloud with one point per distinct position."""

    positions: np.ndarray           # M×3 float64
    colours: np.ndarray | None      # M×3 float64 (mean of the merged points' RGB), or None
    normals: np.ndarray | None      # M×3 float64 (normal of the first merged point), or None
    duplicates: int                 # how many input points were merged away (N − M)


def merge_duplicates(positions: np.ndarray, colours: np.ndarray | None = None,
                     normals: np.ndarray | None = None) -> Merged:
    """One point per distinct position; colours of duplicates are averaged (dropdups=2).

    Without duplicates the input order is kept, so per-point arrays stay aligned with the caller's.
    """
    pos = np.asarray(positions, dtype=np.float64)
    col = None if colours is None else np.asarray(colours, dtype=np.float64)
    nrm = None if normals is None else np.asarray(normals, dtype=np.float64)
    n = pos.shape[0]
    if n < 2:
        return Merged(pos, col, nrm, 0)
    order = _sort_order(pos)
    p = pos[order]
    first = np.ones(n, dtype=bool)
    first[1:] = np.any(p[1:] != p[:-1], axis=1)
    m = int(first.sum())
    if m == n:
        return Merged(pos, col, nrm, 0)
    starts = np.flatnonzero(first)
    counts = np.diff(np.append(starts, n))
    merged_col = None
    if col is not None:
        merged_col = np.add.reduceat(col[order], starts, axis=0) / counts[:, None]
    merged_nrm = None if nrm is None else nrm[order[starts]]
    return Merged(p[starts], merged_col, merged_nrm, n - m)


def _sort_order(pos: np.ndarray) -> np.ndarray:
    """An order that puts equal positions next to each other."""
    lo = pos.min(axis=0)
    span = pos.max(axis=0) - lo
    if np.all(span < (1 << 21)) and np.array_equal(pos, np.round(pos)):
        # Integer grids (the usual case) pack into one int64 key: one sort instead of three.
        q = (pos - lo).astype(np.int64)
        return np.argsort((q[:, 0] << 42) | (q[:, 1] << 21) | q[:, 2], kind="stable")
    return np.lexsort((pos[:, 2], pos[:, 1], pos[:, 0]))

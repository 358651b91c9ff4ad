"""Loading a cloud the way pc_error does: float32 positions, sorted, duplicates per `--dropdups`.

pc_error stores positions and normals as float32, sorts the points lexicographically by (x, y, z)
(stable: equal positions keep their file order) and then treats runs of equal positions by its
`--dropdups` mode:
  0  keep them all (each is a point of its own, and a neighbour of the others at distance 0);
  1  keep the first of each run, with its own colour;
  2  keep the first of each run with the colour averaged over the run, each channel the integer
     sum divided by the count and truncated; with `--neighborsProc=2` the point also carries the
     run's length as a weight for colour averaging.
Normals are never averaged: a kept point keeps the first normal of its run.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DROPDUPS_MODES = (0, 1, 2)


@dataclass
class Prepared:
    """A cloud as pc_error holds it after loading."""

    positions: np.ndarray           # M×3 float64 holding float32 values, in pc_error's order
    colours: np.ndarray | None      # M×3 uint8, or None
    normals: np.ndarray | None      # M×3 float32, or None
    weights: np.ndarray             # M int64: points merged into each one (1 unless dropdups=2
                                    # and neighborsProc=2), pc_error's `nbdup`
    duplicates: int                 # points sharing a position with an earlier one (N − distinct)
    source: np.ndarray              # M int64: the input point each one was taken from


def prepare_cloud(positions: np.ndarray, colours: np.ndarray | None = None,
                  normals: np.ndarray | None = None, dropdups: int = 2,
                  neighbors_proc: int = 1) -> Prepared:
    """Sort a cloud and treat its duplicate positions as pc_error's `--dropdups` does."""
    if dropdups not in DROPDUPS_MODES:
        raise ValueError(f"dropdups must be 0, 1 or 2, got {dropdups}")
    pos = np.asarray(positions).astype(np.float32).astype(np.float64)
    n = pos.shape[0]
    order = _sort_order(pos)
    pos = pos[order]
    col = None if colours is None else np.asarray(colours)[order].astype(np.int64)
    nrm = None if normals is None else np.asarray(normals, dtype=np.float32)[order]
    first = np.ones(n, dtype=bool)
    first[1:] = np.any(pos[1:] != pos[:-1], axis=1)
    starts = np.flatnonzero(first)
    duplicates = n - starts.shape[0]
    weights = np.ones(n, dtype=np.int64)
    if duplicates == 0 or dropdups == 0:
        return Prepared(pos, None if col is None else col.astype(np.uint8), nrm, weights,
                        duplicates, order)
    counts = np.diff(np.append(starts, n))
    if col is not None:
        col = (np.add.reduceat(col, starts, axis=0) // counts[:, None]
               if dropdups == 2 else col[starts])
    weights = counts if dropdups == 2 and neighbors_proc == 2 else np.ones_like(counts)
    return Prepared(pos[starts], None if col is None else col.astype(np.uint8),
                    None if nrm is None else nrm[starts], weights.astype(np.int64), duplicates,
                    order[starts])


def _sort_order(pos: np.ndarray) -> np.ndarray:
    """pc_error's order: lexicographic in (x, y, z), ties in input order."""
    if pos.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    lo = pos.min(axis=0)
    span = pos.max(axis=0) - lo
    if np.all(span < (1 << 21)) and np.array_equal(pos, np.round(pos)):
        # Integer grids (the usual case) pack into one int64 key: one sort instead of three.
        q = (pos - lo).astype(np.int64)
        return np.argsort((q[:, 0] << 42) | (q[:, 1] << 21) | q[:, 2], kind="stable")
    return np.lexsort((pos[:, 2], pos[:, 1], pos[:, 0]))

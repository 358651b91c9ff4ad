"""Colour carrying (docs/bitstream.md §5): the reference colour of each voxel of a predicted
frame, taken from the prediction. Shared by encoder and decoder; numpy + numba only."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..morton import morton_codes, spread3


def carry_colours(target: np.ndarray, pred: np.ndarray, pred_colours: np.ndarray
                  ) -> np.ndarray:
    """Reference colour of each target voxel from the prediction: the predicted voxel at the
    same place, else the nearer (L1) of its Morton-order neighbours in the prediction (ties:
    the predecessor). Integer-only and order-defined, so both sides agree."""
    n = len(target)
    if len(pred) == 0:
        return np.full((n, 3), 128, dtype=np.uint8)
    pc, pv, pcol = _sorted_prediction(pred, pred_colours)
    t = np.ascontiguousarray(target, dtype=np.int64).reshape(-1, 3)
    return pcol[_carry_kernel(t, pc, pv)]


def _sorted_prediction(pred, pred_colours):
    pc, pv, pcol = morton_codes(pred), np.ascontiguousarray(pred, dtype=np.int64), pred_colours
    if np.any(pc[1:] <= pc[:-1]):           # predictions come Morton-sorted; others are sorted
        order = np.argsort(pc, kind="stable")
        pc, pv, pcol = pc[order], pv[order], pcol[order]
    return pc, pv, pcol


@njit(cache=True, nogil=True)
def _carry_kernel(t, pc, pv):
    """Row of the prediction each target voxel takes its colour from. A decoded frame is in
    Morton order, so the search moves forward from the last answer; out of order it bisects."""
    m = pc.shape[0]
    pick = np.empty(t.shape[0], dtype=np.int64)
    hi = 0
    last = np.int64(-1)
    for i in range(t.shape[0]):
        code = (spread3(t[i, 0]) << 2) | (spread3(t[i, 1]) << 1) | spread3(t[i, 2])
        if code < last:
            hi = np.searchsorted(pc, code)
        else:
            while hi < m and pc[hi] < code:
                hi += 1
        last = code
        if hi < m and pc[hi] == code:
            pick[i] = hi
            continue
        lo = max(hi - 1, 0)
        h = min(hi, m - 1)
        d_lo = abs(pv[lo, 0] - t[i, 0]) + abs(pv[lo, 1] - t[i, 1]) + abs(pv[lo, 2] - t[i, 2])
        d_hi = abs(pv[h, 0] - t[i, 0]) + abs(pv[h, 1] - t[i, 1]) + abs(pv[h, 2] - t[i, 2])
        pick[i] = h if d_hi < d_lo else lo
    return pick


def carry_colours_reference(target: np.ndarray, pred: np.ndarray, pred_colours: np.ndarray
                            ) -> np.ndarray:
    """carry_colours in plain numpy, as bitstream.md §5 states it (for the tests)."""
    n = len(target)
    if len(pred) == 0:
        return np.full((n, 3), 128, dtype=np.uint8)
    pc, pv, pcol = _sorted_prediction(pred, pred_colours)
    tc = morton_codes(target)
    hi = np.searchsorted(pc, tc, side="left")
    exact = (hi < len(pc)) & (pc[np.minimum(hi, len(pc) - 1)] == tc)
    lo = np.clip(hi - 1, 0, len(pc) - 1)
    hi_c = np.minimum(hi, len(pc) - 1)
    t = target.astype(np.int64)
    d_lo = np.abs(pv[lo] - t).sum(axis=1)
    d_hi = np.abs(pv[hi_c] - t).sum(axis=1)
    pick = np.where(exact | (d_hi < d_lo), hi_c, lo)
    return pcol[pick]

"""What the sequence encoder and decoder share: decoded frames, grid mapping, frame layout."""
from __future__ import annotations

import threading

from dataclasses import dataclass

import numpy as np
from numba import njit

from .bitstream import ids
from .bitstream.syntax import SequenceHeader
from .morton import morton_codes, spread3
from .motion.predict import KeyFrameSkin, key_frame_skin, predict_frame

# Which chunks follow a frame header, in this order (docs/bitstream.md, "Frame layout").
COMPONENT_NAMES = {ids.CHUNK_GEOMETRY: "geometry", ids.CHUNK_COLOUR: "colour",
                   ids.CHUNK_KEY_SKELETON: "skeleton", ids.CHUNK_BONE_MOTION: "skeleton",
                   ids.CHUNK_BLOCK_MOTION: "skeleton"}


def frame_layout(seq: SequenceHeader, frame_type: int) -> tuple[bytes, ...]:
    """The component chunks a frame of this type carries, in stream order."""
    skel = bool(seq.tools & ids.TOOL_SKELETON_MOTION)
    colour = seq.has_colour
    if frame_type == ids.FRAME_KEY:
        return ((ids.CHUNK_GEOMETRY,) + ((ids.CHUNK_COLOUR,) if colour else ())
                + ((ids.CHUNK_KEY_SKELETON,) if skel else ()))
    blocks = bool(seq.tools & ids.TOOL_BLOCK_MOTION)
    return (((ids.CHUNK_BONE_MOTION,) if skel else ()) + ((ids.CHUNK_BLOCK_MOTION,) if blocks else ())
            + (ids.CHUNK_GEOMETRY,) + ((ids.CHUNK_COLOUR,) if colour else ()))


@dataclass
class DecodedFrame:
    """One decoded frame. `voxels` are integer grid coordinates in decode (Morton) order, at
    `level` (the grid's bits unless decoded at a coarser level of detail)."""

    index: int
    frame_type: int
    pts: int
    voxels: np.ndarray
    colours: np.ndarray | None
    level: int
    seq: SequenceHeader

    @property
    def type_name(self) -> str:
        return ids.FRAME_TYPE_NAMES[self.frame_type]

    @property
    def positions(self) -> np.ndarray:
        """Positions in the input's units: the centre of each voxel (or coarse node)."""
        scale = 1 << (self.seq.grid_bits - self.level)
        centre = (self.voxels.astype(np.float64) + 0.5) * scale - 0.5
        return np.asarray(self.seq.origin) + centre * self.seq.voxel_size

    def __len__(self) -> int:
        return int(self.voxels.shape[0])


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


def point_budget(geometry_bytes: int, prediction_points: int = 0) -> int:
    """The most points a frame may announce for a GEOM payload of this size (bitstream.md §9)."""
    return (ids.POINT_BUDGET_BASE + ids.POINTS_PER_GEOMETRY_BYTE * geometry_bytes
            + prediction_points)


class KeyFramePredictor:
    """The reference of a GOP: the decoded key frame, its skeleton and (computed once, on first
    use) its skinning weights. Encoder and decoder both predict through this object."""

    def __init__(self, voxels: np.ndarray, colours: np.ndarray | None,
                 joints_q: np.ndarray | None, depth: int) -> None:
        self.voxels, self.colours, self.joints_q, self.depth = voxels, colours, joints_q, depth
        self._skin: KeyFrameSkin | None = None
        self._skin_lock = threading.Lock()       # frame threads share a GOP's predictor

    @property
    def skin(self) -> KeyFrameSkin:
        with self._skin_lock:
            if self._skin is None:
                self._skin = key_frame_skin(self.voxels, self.joints_q, self.depth)
            return self._skin

    def predict(self, motion: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """Predicted voxels (Morton order) and colours; motion None = the key frame as is."""
        if motion is None or self.joints_q is None:
            return predict_frame(self.voxels, self.colours, None, None, self.depth)
        return predict_frame(self.voxels, self.colours, self.joints_q, motion, self.depth,
                             self.skin)

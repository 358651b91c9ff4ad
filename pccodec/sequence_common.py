"""What the sequence encoder and decoder share: decoded frames, grid mapping, frame layout."""
from __future__ import annotations

import threading

from dataclasses import dataclass

import numpy as np

from .bitstream import ids
from .bitstream.syntax import SequenceHeader
from .geometry.octree_common import GeometryState
from .motion.predict import ReferenceSkin, reference_skin, predict_frame

# The component each chunk's bytes count towards in reports: "motion" is the side information
# that moves the reference (its skeleton, bone motion, block offsets); the rest is "other".
COMPONENTS = ("geometry", "colour", "motion", "other")
COMPONENT_NAMES = {ids.CHUNK_GEOMETRY: "geometry", ids.CHUNK_COLOUR: "colour",
                   ids.CHUNK_SKELETON: "motion", ids.CHUNK_BONE_MOTION: "motion",
                   ids.CHUNK_BLOCK_MOTION: "motion"}


def frame_layout(seq: SequenceHeader, frame_type: int) -> tuple[bytes, ...]:
    """The component chunks that follow a frame header of this type, in stream order
    (docs/bitstream.md, "Frame layout")."""
    skel = bool(seq.tools & ids.TOOL_SKELETON_MOTION)
    colour = seq.has_colour
    if frame_type == ids.FRAME_KEY:
        return ((ids.CHUNK_GEOMETRY,) + ((ids.CHUNK_COLOUR,) if colour else ())
                + ((ids.CHUNK_SKELETON,) if skel else ()))
    blocks = bool(seq.tools & ids.TOOL_BLOCK_MOTION)
    # A frame that the next one may be predicted from carries its own skeleton, as a key does.
    own = skel and bool(seq.tools & ids.TOOL_PREVIOUS_REFERENCE)
    return (((ids.CHUNK_BONE_MOTION,) if skel else ()) + ((ids.CHUNK_BLOCK_MOTION,) if blocks else ())
            + (ids.CHUNK_GEOMETRY,) + ((ids.CHUNK_COLOUR,) if colour else ())
            + ((ids.CHUNK_SKELETON,) if own else ()))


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
    joints_q: np.ndarray | None = None   # the frame's skeleton, full-grid voxel units

    @property
    def type_name(self) -> str:
        return ids.FRAME_TYPE_NAMES[self.frame_type]

    @property
    def positions(self) -> np.ndarray:
        """Positions in the input's units: the centre of each voxel (or coarse node)."""
        scale = 1 << (self.seq.grid_bits - self.level)
        centre = (self.voxels.astype(np.float64) + 0.5) * scale - 0.5
        return np.asarray(self.seq.origin) + centre * self.seq.voxel_size

    @property
    def time(self) -> float:
        """Presentation time in seconds (pts in units of fps_den/fps_num s)."""
        return self.pts * self.seq.fps_den / self.seq.fps_num

    @property
    def joints(self) -> np.ndarray | None:
        """The frame's skeleton (20×3, input units) when the stream carries one, else None."""
        if self.joints_q is None:
            return None
        return np.asarray(self.seq.origin) + self.joints_q.astype(np.float64) * self.seq.voxel_size

    def __len__(self) -> int:
        return int(self.voxels.shape[0])


def reference_reach(tools: int) -> int:
    """How many frames back a predicted frame's ref_index may name a frame of its GOP besides
    its key frame: 0, 1 with TOOL_PREVIOUS_REFERENCE, 2 with TOOL_INTERLEAVED_REFERENCE too."""
    if not tools & ids.TOOL_PREVIOUS_REFERENCE:
        return 0
    return 2 if tools & ids.TOOL_INTERLEAVED_REFERENCE else 1


def point_budget(geometry_bytes: int, prediction_points: int = 0) -> int:
    """The most points a frame may announce for a GEOM payload of this size (bitstream.md §9)."""
    return (ids.POINT_BUDGET_BASE + ids.POINTS_PER_GEOMETRY_BYTE * geometry_bytes
            + prediction_points)


class ReferencePredictor:
    """What a predicted frame is predicted from: a decoded frame (the GOP's key frame, or with
    TOOL_PREVIOUS_REFERENCE the frame before), its skeleton and (computed once, on first use)
    its skinning weights. Encoder and decoder both predict through this object.
    `geometry_state`: with TOOL_CONTEXT_CARRY, the state the frame's geometry payload ended
    with, which the payloads predicted from it start from (each from its own copy)."""

    def __init__(self, voxels: np.ndarray, colours: np.ndarray | None,
                 joints_q: np.ndarray | None, depth: int,
                 geometry_state: GeometryState | None = None) -> None:
        self.voxels, self.colours, self.joints_q, self.depth = voxels, colours, joints_q, depth
        self.geometry_state = geometry_state
        self._skin: ReferenceSkin | None = None
        self._skin_lock = threading.Lock()       # frame threads share a GOP's predictor

    @property
    def skin(self) -> ReferenceSkin:
        with self._skin_lock:
            if self._skin is None:
                self._skin = reference_skin(self.voxels, self.joints_q, self.depth)
            return self._skin

    def start_state(self) -> GeometryState | None:
        """A copy of geometry_state for a payload predicted from this frame (None: none)."""
        return None if self.geometry_state is None else self.geometry_state.copy()

    def predict(self, motion: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """Predicted voxels (Morton order) and colours; motion None = the key frame as is."""
        if motion is None or self.joints_q is None:
            return predict_frame(self.voxels, self.colours, None, None, self.depth)
        return predict_frame(self.voxels, self.colours, self.joints_q, motion, self.depth,
                             self.skin)

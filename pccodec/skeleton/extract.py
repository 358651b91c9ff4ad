"""Skeletons for a sequence of point clouds: the STC pipeline end to end (encoder side).

Per frame (usable incrementally, see FrameExtractor): normalise, downsample, initial skeleton.
Per sequence (or per window): left/right matching, limbs not seen carried over, the
spatial–temporal adjustment. Results are in the input's coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError, PccodecError
from ..motion.skeleton_io import SkeletonSequence
from ..motion.skeleton_model import COMPONENTS, JOINT_INDEX
from . import preprocess as pre
from .adjustment import AdjustParams, adjust
from .initial import Params, initial_skeleton, onto_body, template
from .matching import match_sequence, order_warnings

NOMINAL_HEIGHT_M = 1.75   # assumed body height when units_per_metre is not given
_ATTACH = {"LArm": "CShoulder", "RArm": "CShoulder", "LLeg": "Waist", "RLeg": "Waist"}
# A limb not seen keeps its last pose for this many frames (0.2 s at 30 fps). A carried pose goes
# stale: on two more windows of the generated walks, where an arm lay on the body for 20-30
# frames, carrying it all the way left arm joints 12-37 cm off (no limit: 8.2 and 6.2 cm of mean
# error; this limit: 6.5 and 5.5; 3 frames made CesiumMan worse, 10 and 15 the walks).
CARRY_FRAMES = 6


@dataclass
class Stages:
    """Joints (F×20×3, input coordinates) after each stage, and what went wrong where;
    `extractor` holds the frames' bodies and normalisation (its keep_inside applies the depth
    limit to other joints, as benchmarks do)."""

    initial: np.ndarray
    matched: np.ndarray
    adjusted: np.ndarray
    warnings: list[str] = field(default_factory=list)
    swaps: list[tuple[int, str]] = field(default_factory=list)
    extractor: FrameExtractor | None = None


class FrameExtractor:
    """Frame-by-frame extraction: the initial skeletons (matching needs the sequence).

    The first frame fixes the rotation (up axis) and the scale (its height) for all later
    frames, so motion between frames is real motion. `push` never raises on a strange body:
    it falls back to the previous skeleton (or a template) and says so in its warnings.
    """

    def __init__(self, up_axis: str | None = None, params: Params | None = None) -> None:
        self.up_axis = up_axis
        self.params = params or Params()
        self.seq_norm: pre.Normalisation | None = None
        self.prev: np.ndarray | None = None      # previous initial joints, sequence coords
        self.forward: np.ndarray | None = None
        self.index = 0
        # Per frame: its downsampled points (float32), normalisation and facing, so that
        # joints moved later (by the adjustment) can be put back inside the body.
        self.bodies: list[tuple[np.ndarray, pre.Normalisation, np.ndarray]] = []
        self.found: list[set[str]] = []          # per frame: the limbs seen in it
        self.leg_lengths: list[float] = []       # per frame with both legs: its leg length

    def push(self, positions: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Initial joints (20×3, input coordinates) and warnings for one frame; the limbs it
        saw are appended to `found`."""
        i = self.index
        self.index += 1
        pts = pre.check_points(positions, f"frame {i}")
        if self.seq_norm is None:
            up = pre.up_vector(pts, self.up_axis)
            self.seq_norm = pre.make_normalisation(pts, up)
        sn = self.seq_norm
        fn = pre.make_normalisation(pts, sn.rotation[1], sn.scale)
        q = pre.voxel_downsample(fn.forward(pts), self.params.grid)
        warns: list[str] = []
        try:
            leg = float(np.median(self.leg_lengths)) if self.leg_lengths else None
            fs = initial_skeleton(q, self.params, self.forward, leg)
            joints, found = fs.joints, fs.found
            if fs.leg_length is not None:
                self.leg_lengths.append(fs.leg_length)
            warns += fs.warnings
            self.forward = fs.forward
        except PccodecError:
            raise
        except Exception as e:  # a degenerate segmentation must not stop a sequence
            warns.append(f"segmentation failed ({type(e).__name__}: {e}); "
                         "skeleton carried over from the previous frame")
            joints, found = template(self.forward if self.forward is not None
                                     else np.array([0.0, 0.0, 1.0])), set()
            if self.prev is not None:
                # Whole previous skeleton, moved with the body's centroid.
                prev_f = fn.forward(sn.inverse(self.prev))
                joints = prev_f - prev_f.mean(axis=0) + joints.mean(axis=0)
                found = set(self.found[-1])
        self.bodies.append((q.astype(np.float32), fn, self.forward if self.forward is not None
                            else np.array([0.0, 0.0, 1.0])))
        self.found.append(set(found))
        self.prev = sn.forward(fn.inverse(joints))
        return sn.inverse(self.prev), [f"frame {i}: {w}" for w in warns]

    def keep_inside(self, joints: np.ndarray) -> np.ndarray:
        """Joints (F×20×3, input coordinates, one per pushed frame) with the thick parts'
        joints moved back to at most `max_depth` below their frame's surface."""
        out = np.array(joints, dtype=np.float64, copy=True)
        for t, (q, fn, fwd) in enumerate(self.bodies):
            qd = q.astype(np.float64)
            out[t] = fn.inverse(onto_body(qd, cKDTree(qd), fn.forward(out[t]), fwd,
                                          self.params.max_depth))
        return out

    def to_sequence_coords(self, joints: np.ndarray) -> np.ndarray:
        assert self.seq_norm is not None
        return self.seq_norm.forward(joints)

    def from_sequence_coords(self, joints: np.ndarray) -> np.ndarray:
        assert self.seq_norm is not None
        return self.seq_norm.inverse(joints)


def extract_stages(frames: Iterable[np.ndarray], up_axis: str | None = None,
                   params: Params | None = None, adjust_params: AdjustParams | None = None,
                   progress: Callable[[Iterable], Iterable] | None = None) -> Stages:
    """Run the whole pipeline; `frames` yields N×3 position arrays (or is a list of them)."""
    fx = FrameExtractor(up_axis, params)
    init, warns = [], []
    it = progress(frames) if progress else frames
    for pos in it:
        a, w = fx.push(pos)
        init.append(a)
        warns += w
    if not init:
        raise InputError("no frames to extract skeletons from")
    initial = np.stack(init)
    m_seq, swaps = match_sequence(fx.to_sequence_coords(initial), fx.found)
    m_seq, filled = _back_fill(_carry_over(m_seq, fx.found), fx.found)
    warns += filled
    warns += order_warnings(m_seq)
    # The adjustment averages a joint's positions over time; in a thick part (the trunk, a
    # knee) that can take it deeper than any one frame put it, so it is brought back.
    adjusted = fx.keep_inside(fx.from_sequence_coords(adjust(m_seq, adjust_params)))
    return Stages(initial, fx.from_sequence_coords(m_seq), adjusted, warns, swaps, fx)


def _carry_over(matched: np.ndarray, found: list[set[str]]) -> np.ndarray:
    """A limb not seen in a frame keeps its pose in the frame before, relative to where it
    hangs, for up to CARRY_FRAMES frames; after that it takes the frame's own guess (the
    standing template's, an arm hanging at the side)."""
    out = matched.copy()
    unseen = dict.fromkeys(_ATTACH, 0)
    for t in range(1, len(out)):
        for comp, anchor in _ATTACH.items():
            unseen[comp] = 0 if comp in found[t] else unseen[comp] + 1
            if 0 < unseen[comp] <= CARRY_FRAMES:
                a, idx = JOINT_INDEX[anchor], list(COMPONENTS[comp])
                out[t, idx] = out[t - 1, idx] - out[t - 1, a] + out[t, a]
    return out


def _back_fill(matched: np.ndarray, found: list[set[str]]) -> tuple[np.ndarray, list[str]]:
    """A limb missed from the first frame on (an arm against the body) carried a standing
    template's pose until it was first seen; it takes the pose it had then instead, relative
    to where it hangs, which is nearer the truth than the template's. (On a generated walk
    whose left arm swings against the body for 5 frames: arm joints 10–14 → 6–8 cm off.)"""
    out, warns = matched.copy(), []
    for comp, anchor in _ATTACH.items():
        first = next((t for t, f in enumerate(found) if comp in f), None)
        if not first:
            continue
        a, idx = JOINT_INDEX[anchor], list(COMPONENTS[comp])
        out[:first, idx] = out[first, idx] - out[first, a] + out[:first, a][:, None]
        span = "frame 0" if first == 1 else f"frames 0-{first - 1}"
        warns.append(f"{span}: {comp} posed as in frame {first}, the first that shows it")
    return out, warns


def extract_skeletons(frames: Iterable[np.ndarray], units_per_metre: float | None = None,
                      up_axis: str | None = None, adjust_stage: bool = True,
                      params: Params | None = None, adjust_params: AdjustParams | None = None,
                      progress: Callable[[Iterable], Iterable] | None = None,
                      ) -> tuple[SkeletonSequence, list[str]]:
    """20-joint skeletons for a sequence of point clouds, in input coordinates.

    `units_per_metre` only labels the result (the method is scale-free); without it the body is
    assumed to be NOMINAL_HEIGHT_M tall.
    """
    frames = list(frames)
    st = extract_stages(frames, up_axis, params, adjust_params, progress)
    warns = list(st.warnings)
    if units_per_metre is None:
        h = float(np.ptp(pre.check_points(frames[0]) @ pre.up_vector(
            pre.check_points(frames[0]), up_axis)))
        units_per_metre = h / NOMINAL_HEIGHT_M
        warns.append(f"units_per_metre not given: assumed a {NOMINAL_HEIGHT_M} m body, "
                     f"{units_per_metre:.4g} units per metre")
    pos = st.adjusted if adjust_stage else st.matched
    seq = SkeletonSequence(pos, float(units_per_metre),
                           extra={"source": "pccodec.skeleton (STC extraction)",
                                  "stage": "adjusted" if adjust_stage else "matched"})
    return seq, warns

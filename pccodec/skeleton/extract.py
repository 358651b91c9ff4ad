"""Skeletons for a sequence of point clouds: the STC pipeline end to end (encoder side).

Per frame (usable incrementally, see FrameExtractor): normalise, downsample, initial skeleton.
Per sequence (or per window): a second reading when the first frames faced the wrong way,
left/right matching, limbs not seen tracked from the frames that did, the spatial–temporal
adjustment. Results are in the input's coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError, PccodecError
from ..motion.skeleton_io import SkeletonSequence
from . import preprocess as pre
from .adjustment import AdjustParams, adjust
from .initial import Params, initial_skeleton, onto_body, template
from .matching import match_sequence, order_warnings
from .tracking import track_limbs

NOMINAL_HEIGHT_M = 1.75   # assumed body height when units_per_metre is not given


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

    def __init__(self, up_axis: str | None = None, params: Params | None = None,
                 forward: np.ndarray | None = None) -> None:
        self.up_axis = up_axis
        self.params = params or Params()
        self.seq_norm: pre.Normalisation | None = None
        self.prev: np.ndarray | None = None      # previous initial joints, sequence coords
        self.forward = forward                   # facing (normalised coords) for the next frame
        # Per frame: +1 / -1 when its feet alone face the way it was read / the other way.
        self.feet_agree: list[int] = []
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
        fn = pre.make_normalisation(pts, self.seq_norm.rotation[1], self.seq_norm.scale)
        return self._read(i, pre.voxel_downsample(fn.forward(pts), self.params.grid), fn)

    def read_again(self, forward: np.ndarray) -> tuple[FrameExtractor, list[np.ndarray],
                                                       list[str]]:
        """A new extractor that reads the frames pushed so far again (from their downsampled
        points) with `forward` as the first frame's facing; its initial joints and warnings."""
        fx = FrameExtractor(self.up_axis, self.params, forward)
        fx.seq_norm, fx.index = self.seq_norm, len(self.bodies)
        init, warns = [], []
        for i, (q, fn, _) in enumerate(self.bodies):
            a, w = fx._read(i, q.astype(np.float64), fn)
            init.append(a)
            warns += w
        return fx, init, warns

    def _read(self, i: int, q: np.ndarray, fn: pre.Normalisation) -> tuple[np.ndarray, list[str]]:
        """The initial skeleton of frame i from its downsampled points `q`."""
        sn = self.seq_norm
        assert sn is not None
        warns: list[str] = []
        try:
            leg = float(np.median(self.leg_lengths)) if self.leg_lengths else None
            fs = initial_skeleton(q, self.params, self.forward, leg)
            joints, found = fs.joints, fs.found
            if fs.leg_length is not None:
                self.leg_lengths.append(fs.leg_length)
            warns += fs.warnings
            self.forward = fs.forward
            if fs.own_forward is not None:
                self.feet_agree.append(1 if fs.own_forward @ fs.forward >= 0 else -1)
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

    def track_limbs(self, joints: np.ndarray) -> tuple[np.ndarray, list[set[str]], list[str]]:
        """Joints (F×20×3, sequence coordinates, one per pushed frame) with the limbs a frame
        did not see tracked from the frames that did (pccodec.skeleton.tracking); also what
        each frame saw after that and the warnings."""
        sn = self.seq_norm
        assert sn is not None
        own = np.stack([fn.forward(sn.inverse(j)) for j, (_, fn, _) in zip(joints, self.bodies)])
        own, found, warns = track_limbs([q.astype(np.float64) for q, _, _ in self.bodies],
                                        own, self.found)
        out = np.stack([sn.forward(fn.inverse(j)) for j, (_, fn, _) in zip(own, self.bodies)])
        return out, found, warns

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
    for pos in progress(frames) if progress else frames:
        a, w = fx.push(pos)
        init.append(a)
        warns += w
    if not init:
        raise InputError("no frames to extract skeletons from")
    if sum(fx.feet_agree) < 0:
        # Each frame reads its facing from the feet, held to the frame before's; when the first
        # frames' feet read it backwards, the rest follow. When most frames' feet, read alone,
        # say the other way, the sequence is read again facing that way from its first frame.
        fx, init, warns = fx.read_again(-fx.bodies[0][2])
        warns.append("facing: the first frames' feet read it backwards, against most frames' "
                     "own; read again facing the other way")
    initial = np.stack(init)
    m_seq, swaps = match_sequence(fx.to_sequence_coords(initial), fx.found)
    m_seq, fx.found, tracked = fx.track_limbs(m_seq)
    warns += tracked
    warns += order_warnings(m_seq)
    # The adjustment averages a joint's positions over time; in a thick part (the trunk, a
    # knee) that can take it deeper than any one frame put it, so it is brought back.
    adjusted = fx.keep_inside(fx.from_sequence_coords(adjust(m_seq, adjust_params)))
    return Stages(initial, fx.from_sequence_coords(m_seq), adjusted, warns, swaps, fx)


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

"""Skeletons for a sequence of point clouds: the STC pipeline end to end (encoder side).

Per frame (usable incrementally, see FrameExtractor): normalise, downsample, initial skeleton,
left/right matching against the previous frame. Per sequence (or per window): the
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
from .matching import match_to, order_warnings

NOMINAL_HEIGHT_M = 1.75   # assumed body height when units_per_metre is not given
_ATTACH = {"LArm": "CShoulder", "RArm": "CShoulder", "LLeg": "Waist", "RLeg": "Waist"}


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
    """Frame-by-frame extraction: initial skeleton + matching to the previous frame.

    The first frame fixes the rotation (up axis) and the scale (its height) for all later
    frames, so motion between frames is real motion. `push` never raises on a strange body:
    it falls back to the previous skeleton (or a template) and says so in its warnings.
    """

    def __init__(self, up_axis: str | None = None, params: Params | None = None) -> None:
        self.up_axis = up_axis
        self.params = params or Params()
        self.seq_norm: pre.Normalisation | None = None
        self.prev: np.ndarray | None = None      # previous matched joints, sequence coords
        self.forward: np.ndarray | None = None
        self.index = 0
        # Per frame: its downsampled points (float32), normalisation and facing, so that
        # joints moved later (by the adjustment) can be put back inside the body.
        self.bodies: list[tuple[np.ndarray, pre.Normalisation, np.ndarray]] = []
        self.found: list[set[str]] = []          # per frame: the limbs seen in it
        self.leg_lengths: list[float] = []       # per frame with both legs: its leg length

    def push(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """(initial joints, matched joints) in input coordinates, and warnings, for one frame."""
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
                found = set(_ATTACH)
        self.bodies.append((q.astype(np.float32), fn, self.forward if self.forward is not None
                            else np.array([0.0, 0.0, 1.0])))
        self.found.append(set(found))
        initial = sn.forward(fn.inverse(joints))
        seq = initial.copy()
        if self.prev is not None:
            seq, _ = match_to(self.prev, seq)
            # A limb not seen in this frame keeps its previous pose relative to where it hangs.
            for comp, anchor in _ATTACH.items():
                if comp not in found:
                    a = JOINT_INDEX[anchor]
                    idx = list(COMPONENTS[comp])
                    seq[idx] = self.prev[idx] - self.prev[a] + seq[a]
        self.prev = seq
        return sn.inverse(initial), sn.inverse(seq), [f"frame {i}: {w}" for w in warns]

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
    init, matched, warns = [], [], []
    it = progress(frames) if progress else frames
    for pos in it:
        a, b, w = fx.push(pos)
        init.append(a)
        matched.append(b)
        warns += w
    if not init:
        raise InputError("no frames to extract skeletons from")
    matched, filled = _back_fill(np.stack(matched), fx.found)
    warns += filled
    m_seq = fx.to_sequence_coords(matched)
    warns += order_warnings(m_seq)
    # The adjustment averages a joint's positions over time; in a thick part (the trunk, a
    # knee) that can take it deeper than any one frame put it, so it is brought back.
    adjusted = fx.keep_inside(fx.from_sequence_coords(adjust(m_seq, adjust_params)))
    swaps = _swaps(np.stack(init), np.stack(matched))
    return Stages(np.stack(init), np.stack(matched), adjusted, warns, swaps, fx)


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


def _swaps(init: np.ndarray, matched: np.ndarray) -> list[tuple[int, str]]:
    out = []
    for t in range(len(init)):
        for comp in ("LArm", "LLeg"):
            idx = list(COMPONENTS[comp])
            if not np.allclose(init[t, idx], matched[t, idx]):
                out.append((t, "arms" if comp == "LArm" else "legs"))
    return out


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

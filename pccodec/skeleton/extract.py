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
from . import selfcheck
from .initial import J, FrameSkeleton, Params, initial_skeleton, onto_body, template
from .matching import match_sequence, order_warnings
from .tracking import track_limbs

NOMINAL_HEIGHT_M = 1.75   # assumed body height when units_per_metre is not given
# A frame read again under another up direction keeps that reading only when its self-check
# score is higher by this much (the readings' scores are noisy by a few hundredths).
RESCUE_MARGIN = 0.05
# The sequence's up: a hypothesis scoring this well on the sample frames is taken without
# trying the other axes (right readings of the tuned clips score 0.52-0.71, wrong ones 0.45
# at most).
CONFIDENT_UP = 0.5


@dataclass
class Stages:
    """Joints (F×20×3, input coordinates) after each stage, and what went wrong where;
    `extractor` holds the frames' bodies and normalisation (its keep_inside applies the depth
    limit to other joints, as benchmarks do); `scores` the adjusted skeletons' self-check
    (pccodec.skeleton.selfcheck) per frame."""

    initial: np.ndarray
    matched: np.ndarray
    adjusted: np.ndarray
    warnings: list[str] = field(default_factory=list)
    swaps: list[tuple[int, str]] = field(default_factory=list)
    extractor: FrameExtractor | None = None
    scores: list[float] = field(default_factory=list)   # per frame self-check, adjusted
    up: np.ndarray | None = None                         # the sequence's up (input coords)


@dataclass
class _Reading:
    """One frame read under one up direction (not yet kept): joints in the frame's own
    normalised coordinates, and what the frame's state needs if it is kept."""

    q: np.ndarray
    fn: pre.Normalisation
    joints: np.ndarray
    found: set[str]
    warns: list[str]
    forward: np.ndarray | None
    skeleton: FrameSkeleton | None
    score: float


class FrameExtractor:
    """Frame-by-frame extraction: the initial skeletons (matching needs the sequence).

    The first frame fixes the rotation (up direction, `up` when given) and the scale (its
    height) for all later frames, so motion between frames is real motion. A frame whose
    skeleton scores poorly under that up direction (pccodec.skeleton.selfcheck) is read again
    under other ones (the previous skeleton's trunk axis, the frame's principal axes) and the
    best reading is kept: a body turning over (a cartwheel, lying down) is read in its own
    frame. `push` never raises on a strange body: it falls back to the previous skeleton (or a
    template) and says so in its warnings.
    """

    def __init__(self, up_axis: str | None = None, params: Params | None = None,
                 forward: np.ndarray | None = None, up: np.ndarray | None = None,
                 rescue: bool = True) -> None:
        self.up_axis = up_axis
        self.up = up
        self.rescue = rescue
        self.params = params or Params()
        self.seq_norm: pre.Normalisation | None = None
        self.prev: np.ndarray | None = None      # previous initial joints, sequence coords
        self.forward = forward                   # facing (normalised coords) for the next frame
        self._forward_rot: np.ndarray | None = None   # the rotation `forward` is expressed in
        # Per frame: +1 / -1 when its feet alone face the way it was read / the other way.
        self.feet_agree: list[int] = []
        self.index = 0
        # Per frame: its downsampled points (float32), normalisation and facing, so that
        # joints moved later (by the adjustment) can be put back inside the body.
        self.bodies: list[tuple[np.ndarray, pre.Normalisation, np.ndarray]] = []
        self.found: list[set[str]] = []          # per frame: the limbs seen in it
        self.leg_lengths: list[float] = []       # per frame with both legs: its leg length
        self.scores: list[float] = []            # per frame: the kept reading's self-check
        self.own_up: list[int] = []              # frames read under an up of their own

    def push(self, positions: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Initial joints (20×3, input coordinates) and warnings for one frame; the limbs it
        saw are appended to `found`."""
        i = self.index
        self.index += 1
        pts = pre.check_points(positions, f"frame {i}")
        if self.seq_norm is None:
            up = self.up if self.up is not None else pre.up_vector(pts, self.up_axis)
            self.seq_norm = pre.make_normalisation(pts, up)
        best = self._read_under(i, pts, self.seq_norm.rotation[1])
        if self.rescue and best.score < selfcheck.POOR:
            for up in self._other_ups(pts):
                r = self._read_under(i, pts, up)
                if r.score > best.score + RESCUE_MARGIN:
                    best = r
            if best.fn.rotation[1] @ self.seq_norm.rotation[1] < 0.999:
                self.own_up.append(i)
        return self._keep(i, best)

    def _other_ups(self, pts: np.ndarray) -> list[np.ndarray]:
        """Up directions to try on a frame that reads poorly: the previous skeleton's trunk
        axis (a body turning over turns gradually), then the frame's principal axes."""
        ups = []
        if self.prev is not None:
            sn = self.seq_norm
            j = sn.inverse(self.prev)
            axis = j[J["CShoulder"]] - j[J["Waist"]]
            if np.linalg.norm(axis) > 0:
                ups.append(axis / np.linalg.norm(axis))
        for a in pre.principal_axes([pts])[:2]:
            ups += [a, -a]
        out: list[np.ndarray] = []
        for u in ups:
            if all(u @ v < np.cos(np.radians(20)) for v in out + [self.seq_norm.rotation[1]]):
                out.append(u)
        return out

    def _read_under(self, i: int, pts: np.ndarray, up: np.ndarray) -> _Reading:
        fn = pre.make_normalisation(pts, up, self.seq_norm.scale)
        return self._read(i, pre.voxel_downsample(fn.forward(pts), self.params.grid), fn)

    def read_again(self, forward: np.ndarray) -> tuple[FrameExtractor, list[np.ndarray],
                                                       list[str]]:
        """A new extractor that reads the frames pushed so far again (from their downsampled
        points, each under the up direction it was read with) with `forward` as the first
        frame's facing; its initial joints and warnings."""
        fx = FrameExtractor(self.up_axis, self.params, forward, self.up, self.rescue)
        fx.seq_norm, fx.index = self.seq_norm, len(self.bodies)
        fx._forward_rot = self.bodies[0][1].rotation if self.bodies else None
        fx.own_up = list(self.own_up)
        init, warns = [], []
        for i, (q, fn, _) in enumerate(self.bodies):
            a, w = fx._keep(i, fx._read(i, q.astype(np.float64), fn))
            init.append(a)
            warns += w
        return fx, init, warns

    def _hint(self, fn: pre.Normalisation) -> np.ndarray | None:
        """The facing carried from the previous frame, in frame `fn`'s coordinates."""
        if self.forward is None or self._forward_rot is None \
                or np.array_equal(self._forward_rot, fn.rotation):
            return self.forward
        f = fn.rotation @ (self._forward_rot.T @ self.forward)
        f[1] = 0.0
        n = np.linalg.norm(f)
        return f / n if n > 1e-6 else None

    def _read(self, i: int, q: np.ndarray, fn: pre.Normalisation) -> _Reading:
        """A reading of frame i from its downsampled points `q`; the extractor's state is
        not changed (see _keep)."""
        sn = self.seq_norm
        assert sn is not None
        warns: list[str] = []
        hint = self._hint(fn)
        fs = None
        try:
            leg = float(np.median(self.leg_lengths)) if self.leg_lengths else None
            fs = initial_skeleton(q, self.params, hint, leg)
            joints, found, forward = fs.joints, fs.found, fs.forward
            warns += fs.warnings
        except PccodecError:
            raise
        except Exception as e:  # a degenerate segmentation must not stop a sequence
            warns.append(f"segmentation failed ({type(e).__name__}: {e}); "
                         "skeleton carried over from the previous frame")
            forward = hint
            joints, found = template(hint if hint is not None
                                     else np.array([0.0, 0.0, 1.0])), set()
            if self.prev is not None:
                # Whole previous skeleton, moved with the body's centroid.
                prev_f = fn.forward(sn.inverse(self.prev))
                joints = prev_f - prev_f.mean(axis=0) + joints.mean(axis=0)
                found = set(self.found[-1])
        score = selfcheck.frame_score(q, joints).score
        return _Reading(q, fn, joints, set(found), warns, forward, fs, score)

    def _keep(self, i: int, r: _Reading) -> tuple[np.ndarray, list[str]]:
        """Keep reading `r` of frame i: initial joints (input coordinates) and warnings."""
        sn = self.seq_norm
        fs = r.skeleton
        if fs is not None:
            if fs.leg_length is not None:
                self.leg_lengths.append(fs.leg_length)
            if fs.own_forward is not None:
                self.feet_agree.append(1 if fs.own_forward @ fs.forward >= 0 else -1)
        if r.forward is not None:
            self.forward, self._forward_rot = r.forward, r.fn.rotation
        self.bodies.append((r.q.astype(np.float32), r.fn, self._hint(r.fn)
                            if self._hint(r.fn) is not None else np.array([0.0, 0.0, 1.0])))
        self.found.append(set(r.found))
        self.scores.append(r.score)
        self.prev = sn.forward(r.fn.inverse(r.joints))
        return sn.inverse(self.prev), [f"frame {i}: {w}" for w in r.warns]

    def track_limbs(self, joints: np.ndarray) -> tuple[np.ndarray, list[set[str]], list[str]]:
        """Joints (F×20×3, sequence coordinates, one per pushed frame) with the limbs a frame
        did not see tracked from the frames that did (pccodec.skeleton.tracking); also what
        each frame saw after that and the warnings. Frames read under an up of their own
        are tracked in the sequence's rotation, so that a limb carried between frames is
        not turned by the difference of their readings."""
        sn = self.seq_norm
        assert sn is not None
        norms = [fn if np.array_equal(fn.rotation, sn.rotation) else
                 pre.make_normalisation(fn.inverse(q), sn.rotation[1], sn.scale)
                 for q, fn, _ in self.bodies]
        own = np.stack([fc.forward(sn.inverse(j)) for j, fc in zip(joints, norms)])
        pts = [q.astype(np.float64) if fc is fn else fc.forward(fn.inverse(q))
               for fc, (q, fn, _) in zip(norms, self.bodies)]
        own, found, warns = track_limbs(pts, own, self.found)
        out = np.stack([sn.forward(fc.inverse(j)) for j, fc in zip(own, norms)])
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

    def frame_scores(self, joints: np.ndarray) -> list[float]:
        """Self-check score of each frame's joints (F×20×3, input coordinates)."""
        return [selfcheck.frame_score(q, fn.forward(j)).score
                for j, (q, fn, _) in zip(joints, self.bodies)]

    def to_sequence_coords(self, joints: np.ndarray) -> np.ndarray:
        assert self.seq_norm is not None
        return self.seq_norm.forward(joints)

    def from_sequence_coords(self, joints: np.ndarray) -> np.ndarray:
        assert self.seq_norm is not None
        return self.seq_norm.inverse(joints)


def up_hypotheses(clouds: list[np.ndarray]) -> list[np.ndarray]:
    """Up directions worth trying for a sequence: the first frame's guess (pre.up_vector) and
    its opposite, then both signs of the principal axes of all frames pooled; one of any two
    within 20°."""
    first = pre.up_vector(clouds[0], None)
    ups = [first, -first]
    for a in pre.principal_axes(clouds):
        ups += [a, -a]
    out: list[np.ndarray] = []
    for u in ups:
        if all(u @ v < np.cos(np.radians(20)) for v in out):
            out.append(u)
    return out


def choose_up(clouds: list[np.ndarray], params: Params | None = None, samples: int = 3
              ) -> tuple[np.ndarray, list[tuple[np.ndarray, float]]]:
    """The sequence's up direction (input coordinates): each hypothesis reads `samples`
    frames spread over the sequence and is scored by their mean self-check times the
    steadiness of their bone lengths; the best is kept. The first frame's guess and its
    opposite are tried first, and when one of them scores at least CONFIDENT_UP the other
    axes are not tried (they cost more than a good reading: a body read sideways cuts into
    many more patches). Also every hypothesis tried, with its score."""
    idx = np.unique(np.linspace(0, len(clouds) - 1, min(samples, len(clouds))).round()
                    .astype(int))
    sample = [clouds[i] for i in idx]
    scored: list[tuple[np.ndarray, float]] = []
    for k, up in enumerate(up_hypotheses(clouds)):
        if k == 2 and max(t[1] for t in scored) >= CONFIDENT_UP:
            break
        fx = FrameExtractor(params=params, up=up, rescue=False)
        joints = np.stack([fx.push(c)[0] for c in sample])
        scored.append((up, float(np.mean(fx.scores)) * selfcheck.steadiness(
            fx.to_sequence_coords(joints))))
    return max(scored, key=lambda t: t[1])[0], scored


def extract_stages(frames: Iterable[np.ndarray], up_axis: str | None = None,
                   params: Params | None = None, adjust_params: AdjustParams | None = None,
                   progress: Callable[[Iterable], Iterable] | None = None) -> Stages:
    """Run the whole pipeline; `frames` yields N×3 position arrays (or is a list of them).
    Without `up_axis` the up direction is chosen among hypotheses (choose_up)."""
    frames = [pre.check_points(f, f"frame {i}") for i, f in enumerate(frames)]
    if not frames:
        raise InputError("no frames to extract skeletons from")
    up = choose_up(frames, params)[0] if up_axis is None else pre.up_vector(frames[0], up_axis)
    fx = FrameExtractor(up_axis, params, up=up)
    init, warns = [], []
    for pos in progress(frames) if progress else frames:
        a, w = fx.push(pos)
        init.append(a)
        warns += w
    if sum(fx.feet_agree) < 0:
        # Each frame reads its facing from the feet, held to the frame before's; when the first
        # frames' feet read it backwards, the rest follow. When most frames' feet, read alone,
        # say the other way, the sequence is read again facing that way from its first frame.
        fx, init, warns = fx.read_again(-fx.bodies[0][2])
        warns.append("facing: the first frames' feet read it backwards, against most frames' "
                     "own; read again facing the other way")
    if fx.own_up:
        warns.append(f"{len(fx.own_up)} frames read under an up direction of their own "
                     f"(their skeleton scored poorly under the sequence's): "
                     + ", ".join(map(str, fx.own_up[:10])) + (" ..." if len(fx.own_up) > 10
                                                              else ""))
    initial = np.stack(init)
    m_seq, swaps = match_sequence(fx.to_sequence_coords(initial), fx.found)
    m_seq, fx.found, tracked = fx.track_limbs(m_seq)
    warns += tracked
    warns += order_warnings(m_seq)
    # The adjustment averages a joint's positions over time; in a thick part (the trunk, a
    # knee) that can take it deeper than any one frame put it, so it is brought back.
    adjusted = fx.keep_inside(fx.from_sequence_coords(adjust(m_seq, adjust_params)))
    matched = fx.from_sequence_coords(m_seq)
    # The adjustment assumes smooth motion; a body turning fast (a cartwheel) breaks that and
    # a frame's adjusted skeleton can explain its points poorly where the frame's own did
    # better: then the frame keeps its own.
    scores, own_scores = fx.frame_scores(adjusted), fx.frame_scores(matched)
    kept = [t for t in range(len(scores))
            if scores[t] < selfcheck.POOR and own_scores[t] > scores[t] + RESCUE_MARGIN]
    for t in kept:
        adjusted[t], scores[t] = matched[t], own_scores[t]
    if kept:
        warns.append(f"adjustment undone in {len(kept)} frames whose own skeleton explains "
                     "their points better (fast turning?): " + ", ".join(map(str, kept[:10])))
    poor = selfcheck.poor_frames_warning(scores)
    if poor:
        warns.append(poor)
    return Stages(initial, matched, adjusted, warns, swaps, fx, scores, up)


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
        h = float(np.ptp(pre.check_points(frames[0]) @ st.up))
        units_per_metre = h / NOMINAL_HEIGHT_M
        warns.append(f"units_per_metre not given: assumed a {NOMINAL_HEIGHT_M} m body, "
                     f"{units_per_metre:.4g} units per metre")
    pos = st.adjusted if adjust_stage else st.matched
    seq = SkeletonSequence(pos, float(units_per_metre),
                           extra={"source": "pccodec.skeleton (STC extraction)",
                                  "stage": "adjusted" if adjust_stage else "matched",
                                  "up": [round(float(v), 6) for v in st.up],
                                  "self_check": [round(v, 3) for v in st.scores]})
    return seq, warns

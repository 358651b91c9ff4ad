"""Writing .spc streams: grid choice, key/predicted frame decisions, chunk layout.

Mirrors sequence_decoder.py step for step; the encoder runs the decoder's own prediction
(ReferencePredictor) so both sides predict from identical integers.
"""
from __future__ import annotations

import json
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import BinaryIO, Callable, Collection

import numpy as np

from .attributes.carry import carry_colours
from .attributes.colour_encoder import encode_colours, payload_method
from .attributes.fast_colour_decoder import decode_fast_colours
from .attributes.fast_colour_encoder import encode_fast_colours
from .attributes.colour_syntax import METHOD_MIN_MINOR, METHOD_RAHT_MIX, read_skip_levels
from .bitstream import ids
from .bitstream.container import ChunkWriter
from .bitstream.syntax import (FrameHeader, FrameIndex, IndexEntry, SequenceHeader,
                               write_end, write_frame_header, write_frame_index,
                               write_sequence_header)
from .geometry.octree_common import GeometryState, morton_order
from .geometry.fast_encoder import encode_fast_geometry
from .geometry.octree_encoder import encode_geometry
from .geometry.tolerance import apply_tolerance
from .motion.block_motion import apply_block_motion
from .motion.block_search import BLOCK_LOG2, BLOCK_LOG2_LOSSLESS, RADIUS, search_block_offsets
from .motion.motion_estimation import (estimate_motion, motion_steps, quantise_skeleton,
                                       residual_count, target_codes)
from .motion.skinning_common import identity_transforms
from .motion.motion_syntax import (MAX_MOTION_BLOCKS, write_block_motion, write_bone_motion,
                                   write_key_skeleton)
from .errors import InputError
from .presets import DEFAULT_PRESET, PRESETS
from .sequence_common import (COMPONENT_NAMES, ReferencePredictor, frame_layout, point_budget,
                              reference_reach)
from .voxelize import Grid

# Lossy colour: frames between searches for the skipped levels; the others reuse the last
# frame's (docs/colour-coding.md, "Skipped levels in a sequence").
SKIP_SEARCH_INTERVAL = 8

# Context carry: predicted frames of fewer voxels than this are also coded from a fresh coder
# state (FLAG_FRESH), and the smaller payload kept. On the walk at voxel size 8 (12k voxels)
# the carried state cost 7-10 % more; on every frame of loot (780k) it saves 7-10 %.
FRESH_TRIAL_POINTS = 1 << 17


_BALANCED = PRESETS[DEFAULT_PRESET]


@dataclass
class EncoderOptions:
    """Every default is the `balanced` preset's (pccodec/presets.py). colour_qp and tolerance
    may change between add_frame() calls (rate control, pccodec/rate_control.py)."""

    colour_qp: int = 0                  # 0 = lossless colour
    intra_only: bool = False
    motion: str = _BALANCED.motion      # "skeleton" | "none"
    tolerance: float = 0.0              # lossy predicted geometry: voxels kept within T
    prune: int = _BALANCED.prune        # with a tolerance: drop missed specks this small
    block_motion: bool = _BALANCED.block_motion   # predicted frames refine the skinning per block
    block_log2: int | None = None       # block edge 2^b; None: 32³ lossless, 16³ with a tolerance
    gop_threshold: float = _BALANCED.gop_threshold  # key frame when a predicted frame costs more
                                        # than this fraction of a key frame; >= 1: only max_gop
    max_gop: int = _BALANCED.max_gop
    reference: str = _BALANCED.reference  # "key" | "previous" | "interleaved": what predicted
                                        # frames are predicted from
    context_carry: bool = _BALANCED.context_carry  # predicted geometry starts from its
                                        # reference's coder state
    motion_steps: bool = _BALANCED.motion_steps   # bone motion on grid-fitted steps, w derived
    colour_inter: bool = _BALANCED.colour_inter   # lossy predicted colour may use inter RAHT
    threads: int = 1                    # > 1: motion searches of later frames run meanwhile
    tolerance_tool: bool = False        # announce the tolerance tool even while tolerance is 0
                                        # (a rate controller may raise it later)
    keep_decoded: bool = False          # FrameReport.decoded holds what the decoder will have
    fast: bool = False                  # the fast-decoding profile (TOOL_FAST_CODING): its
                                        # geometry and colour coding, no context carry


@dataclass
class FrameReport:
    index: int
    frame_type: int
    points: int
    input_points: int
    bytes: dict[str, int] = field(default_factory=dict)
    missed_fraction: float | None = None    # target voxels the prediction does not contain
    residual_voxels: int | None = None      # |target XOR prediction| before any tolerance
    cost_ratio: float | None = None         # predicted / estimated key-frame bytes, no colour
    decoded: tuple | None = None            # (voxels, colours) as decoded, with keep_decoded

    @property
    def total_bytes(self) -> int:
        return sum(self.bytes.values())

    @property
    def shape_bytes(self) -> int:
        """Everything but colour: what the GOP decision weighs (docs/design.md)."""
        return self.total_bytes - self.bytes.get("colour", 0)


@dataclass
class _Prediction:
    """What a predicted frame is predicted as: its reference moved by the bone motion, then by
    the blocks' offsets."""
    ref_index: int
    predictor: ReferencePredictor
    motion: np.ndarray | None           # the MOTN transforms; None without a skeleton
    blocks: bytes | None                # the BLKM payload; None without TOOL_BLOCK_MOTION
    voxels: np.ndarray                  # Morton order
    colours: np.ndarray | None


@dataclass
class _Key:
    index: int
    refs: dict[int, ReferencePredictor]  # frames of the GOP later frames may be predicted from
    shape_bytes_per_point: float
    prev_motion: np.ndarray | None = None
    gop_len: int = 1


class SequenceEncoder:
    """Encode frames one at a time into `f`. `frame_count` must be known up front (it goes into
    the sequence header); the frame index is written on close().

    first_frame > 0 codes a segment of a longer stream (pccodec.scaleout): frames from that
    index on, the first a key frame, nothing carried over from the frames before; the caller
    stops with shutdown() instead of close(), and the join writes the index and end.
    still_frames: frames (numbered as the stream numbers them) whose skeleton is unusable; they
    are coded without skeletal deformation (or with the motion searched from the reference's
    own skeleton, when that predicts them better), never with motion from their joints."""

    def __init__(self, f: BinaryIO, grid: Grid, frame_count: int, fps: tuple[int, int],
                 has_colour: bool, options: EncoderOptions,
                 skeleton_joints: Callable[[int], np.ndarray] | None = None,
                 frame_names: list[str] | None = None, settings: dict | None = None,
                 first_frame: int = 0, still_frames: Collection[int] = ()) -> None:
        self.opt = options
        self.grid = grid
        predicted = not options.intra_only and frame_count > 1
        use_skeleton = predicted and options.motion == "skeleton" and skeleton_joints is not None
        tools = ((ids.TOOL_COLOUR if has_colour else 0)
                 | (ids.TOOL_PREDICTED_FRAMES if predicted else 0)
                 | (ids.TOOL_SKELETON_MOTION if use_skeleton else 0)
                 | (ids.TOOL_GEOMETRY_TOLERANCE
                    if predicted and (options.tolerance or options.tolerance_tool) else 0)
                 | (ids.TOOL_BLOCK_MOTION if predicted and options.block_motion else 0)
                 | (ids.TOOL_PREVIOUS_REFERENCE
                    if predicted and options.reference in ("previous", "interleaved") else 0)
                 | (ids.TOOL_INTERLEAVED_REFERENCE
                    if predicted and options.reference == "interleaved" else 0)
                 | (ids.TOOL_CONTEXT_CARRY
                    if predicted and options.context_carry and not options.fast else 0)
                 | (ids.TOOL_MOTION_STEPS if use_skeleton and options.motion_steps else 0)
                 | (ids.TOOL_FAST_CODING if options.fast else 0))
        self.seq = SequenceHeader(frame_count, fps[0], fps[1], grid.bits, grid.origin,
                                  grid.voxel_size,
                                  ids.COLOUR_RGB8 if has_colour else ids.COLOUR_NONE, tools,
                                  ids.SKELETON_STC20 if use_skeleton else ids.SKELETON_NONE)
        self._joints = skeleton_joints if use_skeleton else None
        # Frames whose skeleton was found unusable (no person-like shape): their motion is
        # never taken from it.
        self._still = frozenset(still_frames)
        minor = stream_minor(tools, payload_method(options.colour_qp) if has_colour else None,
                             options.colour_inter)
        self._inter_colour = minor >= ids.MINOR_COLOUR_INTER
        self._w = ChunkWriter(f, minor)
        self._w.chunk(ids.CHUNK_SEQUENCE_HEADER, write_sequence_header(self.seq))
        if (frame_names or settings) and not first_frame:
            # informative only (docs/bitstream.md, `meta`): spc-decode's names, spc-info's
            # settings; a later segment's stream has none, as the join keeps the first's
            meta = {"encoder": "pccodec", **({"frame_names": frame_names} if frame_names else {}),
                    **(settings or {})}
            self._w.chunk(ids.CHUNK_METADATA, json.dumps(meta).encode("utf-8"))
        self._index = FrameIndex()
        self._key: _Key | None = None
        self._n = first_frame
        self._skips: tuple[int, int] | None = None     # skip levels of the last lossy colour
        # Motion searches started ahead (prefetch): frame -> (reference frame, voxels, future).
        self._pool = (ThreadPoolExecutor(options.threads, thread_name_prefix="spc-motion")
                      if options.threads > 1 and self._joints is not None else None)
        self._ahead: dict[int, tuple[int, np.ndarray, Future]] = {}
        self._chained = bool(tools & ids.TOOL_PREVIOUS_REFERENCE)
        self._reach = reference_reach(tools)
        self._carry = bool(tools & ids.TOOL_CONTEXT_CARRY)
        self._steps = motion_steps(grid.bits) if tools & ids.TOOL_MOTION_STEPS else None
        self._block_log2 = (options.block_log2 if options.block_log2 is not None
                            else BLOCK_LOG2 if options.tolerance or options.tolerance_tool
                            else BLOCK_LOG2_LOSSLESS)
        self._refs: dict[int, ReferencePredictor] = {}   # chained: references built ahead

    def prefetch(self, i: int, voxels: np.ndarray,
                 previous: dict[int, np.ndarray] | None = None) -> None:
        """Start the motion search of frame i in the background (with threads > 1), against
        the current key frame, or with --reference previous / interleaved against frame i - 1
        / i - 2, whose voxels `previous` maps from their index (geometry is lossless there, so
        they are its decoded voxels whether it becomes a key or a predicted frame, and it
        carries its own skeleton). add_frame(i,
        voxels) — the same array object — then uses the result if frame i is still predicted
        from that reference; otherwise it searches again. The stream is the same either way:
        the search depends only on the reference and frame i."""
        key = self._key
        if self._pool is None:
            return
        if self._chained:
            # frame i - 1 may become a key frame: then the guess is wrong and add_frame searches
            ref_index = self._ref_of(i, key.index if key is not None else self._n)
            if previous is None or ref_index not in previous:
                return
            ref = (key.refs[ref_index] if key is not None and ref_index in key.refs
                   else self._built_ahead(ref_index, previous[ref_index]))
        elif key is None:
            return
        else:
            ref_index, ref = key.index, key.refs[key.index]
        old = self._ahead.get(i)
        if old is not None:
            if old[0] == ref_index and old[1] is voxels:
                return
            old[2].cancel()             # started against an earlier key frame
        self._ahead[i] = (ref_index, voxels, self._pool.submit(self._search, ref, i, voxels))

    def _ref_of(self, i: int, key_index: int) -> int:
        """The index of the frame that frame i is predicted from, in the GOP of key frame
        `key_index`."""
        return key_index if not self._reach else max(key_index, i - self._reach)

    def _built_ahead(self, j: int, voxels: np.ndarray) -> ReferencePredictor:
        """Frame j as the next frame's reference, built before frame j is coded (chained)."""
        if j not in self._refs:
            depth = self.seq.grid_bits
            v = voxels[morton_order(voxels, depth)]
            self._refs[j] = ReferencePredictor(v, None, quantise_skeleton(self._joints(j),
                                                                              depth), depth)
        return self._refs[j]

    def _reference(self, i: int, voxels: np.ndarray, colours: np.ndarray | None,
                   joints: np.ndarray | None, gstate: GeometryState | None
                   ) -> ReferencePredictor:
        """The reference frame i leaves to the frames after it: the one the motion threads
        built ahead when it holds the same frame (so its weights are computed once), with the
        state its geometry payload ended with."""
        ahead = self._refs.pop(i, None)
        for j in [j for j in self._refs if j < i]:
            del self._refs[j]
        if (ahead is not None and joints is not None and np.array_equal(ahead.voxels, voxels)
                and np.array_equal(ahead.joints_q, joints)):
            ahead.colours, ahead.geometry_state = colours, gstate
            return ahead
        return ReferencePredictor(voxels, colours, joints, self.seq.grid_bits, gstate)

    def _search(self, ref: ReferencePredictor, i: int, voxels: np.ndarray, ahead: bool = True
                ) -> tuple[np.ndarray, np.ndarray | None]:
        """Frame i's bone motion against `ref` and, searched ahead in a block-motion stream, the
        block offsets of the prediction it gives (so a motion thread does that search too; on
        the coding thread they are searched once the prediction is made anyway)."""
        if i in self._still:
            motion = _without_skeleton(ref, voxels, self.seq.grid_bits, self._steps)
        else:
            motion = estimate_motion(ref.voxels, ref.joints_q, voxels, self._joints(i),
                                     self.seq.grid_bits, skin=ref.skin, steps=self._steps)
            motion = _no_worse_than_still(ref, motion, voxels, self.seq.grid_bits, self._steps)
        if not ahead or not self.seq.tools & ids.TOOL_BLOCK_MOTION:
            return motion, None
        return motion, self._block_offsets(ref.predict(motion)[0], voxels)

    def _block_offsets(self, pred: np.ndarray, target: np.ndarray) -> np.ndarray:
        return search_block_offsets(pred, target, self._block_log2, RADIUS)

    def _motion(self, key: "_Key", ref_index: int, i: int, voxels: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray | None]:
        ahead = self._ahead.pop(i, None)
        if ahead is not None and ahead[0] == ref_index and ahead[1] is voxels:
            return ahead[2].result()
        if ahead is not None:
            ahead[2].cancel()
        return self._search(key.refs[ref_index], i, voxels, ahead=False)

    def _colours(self, voxels: np.ndarray, colours: np.ndarray, ref: np.ndarray | None) -> bytes:
        """A colour payload. Lossy, a frame reuses the last frame's skipped levels, and every
        SKIP_SEARCH_INTERVAL frames searches again from them (each step of that search is a
        whole trial coding)."""
        if self.opt.fast:
            return encode_fast_colours(voxels, colours, self.seq.grid_bits, self.opt.colour_qp,
                                       reference=ref)
        search = self._n % SKIP_SEARCH_INTERVAL == 0
        payload = encode_colours(voxels, colours, self.seq.grid_bits, qp=self.opt.colour_qp,
                                 reference=ref, skip_hint=self._skips, skip_search=search,
                                 inter_raht=self._inter_colour)
        if self.opt.colour_qp:
            self._skips = read_skip_levels(payload, payload[1], self.seq.grid_bits)
        return payload

    def _decoded_colours(self, voxels, colours, chunks, ref):
        """The colours the decoder will have for a frame whose chunks are `chunks`."""
        if colours is None or not self.opt.colour_qp:
            return colours
        payload = next(p for c, p in chunks if c == ids.CHUNK_COLOUR)
        return self._decode_colours(voxels, payload, ref)

    def _decode_colours(self, voxels, payload, ref):
        if self.opt.fast:
            return decode_fast_colours(voxels, payload, self.seq.grid_bits, reference=ref)
        from .attributes.colour_decoder import decode_colours
        return decode_colours(voxels, payload, self.seq.grid_bits, reference=ref)

    def _encode_geometry(self, voxels, prediction=None, state=None, fresh=False):
        if self.opt.fast:
            return encode_fast_geometry(voxels, self.seq.grid_bits, prediction=prediction)
        return encode_geometry(voxels, self.seq.grid_bits, prediction=prediction, state=state,
                               fresh=fresh)

    # --- frame decisions ----------------------------------------------------------------------
    def add_frame(self, voxels: np.ndarray, colours: np.ndarray | None,
                  input_points: int | None = None) -> FrameReport:
        """Code one frame of unique voxels (and colours when the stream has colour)."""
        i = self._n
        if i >= self.seq.frame_count:
            raise InputError("more frames than the sequence header announced")
        if not self.seq.has_colour:
            colours = None
        npts = len(voxels) if input_points is None else input_points
        chunks, report = None, None
        if self._key is not None and self._key.gop_len < self.opt.max_gop:
            chunks, report = self._try_predicted(i, voxels, colours, npts)
        if chunks is None:
            chunks, report = self._code_key(i, voxels, colours, npts)
        _check_layout(self.seq, report.frame_type, chunks)
        off = self._w.pos
        for ctype, payload in chunks:
            self._w.chunk(ctype, payload)
        self._index.entries.append(IndexEntry(off, self._w.pos - off, report.frame_type, i))
        self._n += 1
        return report

    def _code_key(self, i, voxels, colours, npts):
        seq = self.seq
        gstate = GeometryState() if self._carry else None
        payload, order = self._encode_geometry(voxels, state=gstate)
        _check_budget(i, len(voxels), len(payload), 0)
        voxels = voxels[order]
        chunks = [(ids.CHUNK_FRAME_HEADER,
                   write_frame_header(FrameHeader(i, ids.FRAME_KEY, i, len(voxels), i))),
                  (ids.CHUNK_GEOMETRY, payload)]
        cpay = None
        if colours is not None:
            colours = colours[order]
            cpay = self._colours(voxels, colours, None)
            chunks.append((ids.CHUNK_COLOUR, cpay))
        joints, skeleton = self._frame_skeleton(i)
        chunks += skeleton
        report = _report(i, ids.FRAME_KEY, len(voxels), npts, chunks)
        if seq.tools & ids.TOOL_PREDICTED_FRAMES:
            # Predict from what the decoder will have: lossy colour must be decoded colour.
            dec_colours = colours
            if colours is not None and self.opt.colour_qp:
                dec_colours = self._decode_colours(voxels, cpay, None)
            self._key = _Key(i, {i: self._reference(i, voxels, dec_colours, joints, gstate)},
                             report.shape_bytes / max(len(voxels), 1))
        if self.opt.keep_decoded:
            report.decoded = (voxels, self._decoded_colours(voxels, colours, chunks, None))
        return chunks, report

    def _frame_skeleton(self, i: int) -> tuple[np.ndarray | None, list[tuple[bytes, bytes]]]:
        """Frame i's own skeleton, quantised, and its SKEL chunk (none without a skeleton)."""
        if self._joints is None:
            return None, []
        joints = quantise_skeleton(self._joints(i), self.seq.grid_bits)
        return joints, [(ids.CHUNK_SKELETON, write_key_skeleton(joints))]

    def _try_predicted(self, i, target, colours, npts):
        """Code frame i against its reference (the key frame, the frame before, or interleaved
        the one before that), in docs/design.md's pipeline order: prediction (motion, skinning,
        blocks), tolerance, geometry, the GOP decision, colour. (None, None) when a key frame
        is the better choice."""
        key = self._key
        pred = self._predict(key, i, target)
        residual, missed = _prediction_stats(target, pred.voxels, self.seq.grid_bits)
        if self.opt.tolerance:
            target, colours = apply_tolerance(target, pred.voxels, self.opt.tolerance,
                                               colours, self.opt.prune)
        geometry, order, gstate = self._predicted_geometry(i, target, pred)
        target = target[order]
        chunks = [(ids.CHUNK_FRAME_HEADER, write_frame_header(
            FrameHeader(i, ids.FRAME_PREDICTED, i, len(target), pred.ref_index)))]
        if pred.motion is not None:
            chunks.append((ids.CHUNK_BONE_MOTION, write_bone_motion(pred.motion, key.prev_motion,
                                                                      self._steps)))
        if pred.blocks is not None:
            chunks.append((ids.CHUNK_BLOCK_MOTION, pred.blocks))
        chunks.append((ids.CHUNK_GEOMETRY, geometry))
        # Chained, the frames after this one may be predicted from it: it carries its skeleton.
        joints, skeleton = self._frame_skeleton(i) if self._chained else (None, [])
        cost_ratio = self._cost_ratio(i, chunks + skeleton, len(target), npts)
        if self.opt.gop_threshold < 1 and cost_ratio > self.opt.gop_threshold:
            return None, None
        if colours is not None:
            payload, colours = self._predicted_colours(target, colours[order], pred)
            chunks.append((ids.CHUNK_COLOUR, payload))
        chunks += skeleton
        if self._chained:
            self._keep_reference(key, i, target, colours, joints, gstate)
        report = _report(i, ids.FRAME_PREDICTED, len(target), npts, chunks)
        report.missed_fraction = missed
        report.residual_voxels = residual
        report.cost_ratio = cost_ratio
        if self.opt.keep_decoded:
            report.decoded = (target, colours)
        key.prev_motion = pred.motion
        key.gop_len += 1
        return chunks, report

    def _predict(self, key: _Key, i: int, target: np.ndarray) -> _Prediction:
        """Frame i's prediction: the bone motion from its skeleton, the reference skinned by it
        exactly as the decoder does (ReferencePredictor), then moved by blocks."""
        ref_index = self._ref_of(i, key.index)
        predictor = key.refs[ref_index]
        motion = offsets = None
        if self._joints is not None:
            motion, offsets = self._motion(key, ref_index, i, target)
        voxels, colours = predictor.predict(motion)
        blocks = None
        if self.seq.tools & ids.TOOL_BLOCK_MOTION:
            if offsets is None:
                offsets = self._block_offsets(voxels, target)
            voxels, colours, blocks = _block_motion(voxels, colours, offsets, self.seq.grid_bits,
                                                    self._block_log2)
        return _Prediction(ref_index, predictor, motion, blocks, voxels, colours)

    def _predicted_geometry(self, i: int, target: np.ndarray, pred: _Prediction
                            ) -> tuple[bytes, np.ndarray, GeometryState | None]:
        """The GEOM payload of the target against the prediction, its Morton order and the
        coder state it ends with (context carry: it starts from the reference's)."""
        gstate = pred.predictor.start_state() if self._carry else None
        payload, order = self._encode_geometry(target, prediction=pred.voxels, state=gstate)
        if gstate is not None and len(target) < FRESH_TRIAL_POINTS:
            # A small frame (a coarse grid, few coded bits) may do better from a fresh state
            # than from one its reference's much larger payload tuned: keep the smaller.
            fresh = GeometryState()
            alt, alt_order = self._encode_geometry(target, prediction=pred.voxels, state=fresh,
                                                   fresh=True)
            if len(alt) < len(payload):
                payload, order, gstate = alt, alt_order, fresh
        _check_budget(i, len(target), len(payload), len(pred.voxels))
        return payload, order, gstate

    def _cost_ratio(self, i: int, chunks: list[tuple[bytes, bytes]], points: int,
                    npts: int) -> float:
        """The GOP decision's measure: this frame's bytes over what a key frame would cost (the
        key frame's bytes per point times this frame's points), colour left out: a predicted
        frame's colour falls back to intra coding when that is cheaper, so it never gains from
        a key frame, and lossless colour (90 % of loot's bits) would otherwise hide what the
        prediction saves. So it is decided before colour is coded."""
        coded = _report(i, ids.FRAME_PREDICTED, points, npts, chunks).total_bytes
        return coded / max(self._key.shape_bytes_per_point * points, 1e-9)

    def _predicted_colours(self, target: np.ndarray, colours: np.ndarray, pred: _Prediction
                           ) -> tuple[bytes, np.ndarray]:
        """The COLR payload against the prediction's colours carried onto the target, and the
        colours a frame predicted from this one starts from (decoded ones, when lossy; also kept
        for the report with keep_decoded)."""
        ref = carry_colours(target, pred.voxels, pred.colours)
        payload = self._colours(target, colours, ref)
        if (self._chained or self.opt.keep_decoded) and self.opt.colour_qp:
            colours = self._decode_colours(target, payload, ref)
        return payload, colours

    def _keep_reference(self, key: _Key, i: int, voxels: np.ndarray,
                        colours: np.ndarray | None, joints: np.ndarray | None,
                        gstate: GeometryState | None) -> None:
        """Chained: frame i becomes a reference of the frames after it, and the frames beyond
        the reach of those stop being one."""
        key.refs[i] = self._reference(i, voxels, colours, joints, gstate)
        for j in [j for j in key.refs if j <= i - self._reach]:
            del key.refs[j]

    def close(self) -> None:
        self.shutdown()
        if self._n != self.seq.frame_count:
            raise InputError(f"{self._n} frames coded, {self.seq.frame_count} announced")
        idx_off = self._w.chunk(ids.CHUNK_FRAME_INDEX, write_frame_index(self._index))
        self._w.chunk(ids.CHUNK_END, write_end(idx_off))

    def shutdown(self) -> None:
        """Stop the background searches (close() does it; call it when abandoning)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._ahead.clear()
        self._refs.clear()


def stream_minor(tools: int, colour_method: int | None, colour_inter: bool = True) -> int:
    """The oldest minor version (bitstream.md §2.1) that allows these tools and this colour
    method (None: no colour), from the tables of the minor each first appeared in;
    `colour_inter`: lossy predicted colour may use inter RAHT."""
    needs = [m for tool, m in ids.TOOL_MIN_MINOR.items() if tools & tool]
    if colour_method is not None:
        needs.append(METHOD_MIN_MINOR[colour_method])
        if colour_inter and colour_method == METHOD_RAHT_MIX and tools & ids.TOOL_PREDICTED_FRAMES:
            needs.append(ids.MINOR_COLOUR_INTER)     # lossy predicted colour: inter RAHT
    return max([ids.MINOR_BASE, *needs])


def _prediction_stats(target: np.ndarray, pred: np.ndarray, depth: int) -> tuple[int, float]:
    """|target XOR prediction| and the fraction of the target the prediction misses (before
    any tolerance): the report's measures of the prediction."""
    # target and prediction are both unique voxels: |XOR| = |T| + |P| - 2 |T ∩ P|
    residual = residual_count(pred, target_codes(target, depth))
    common = (len(target) + len(pred) - residual) // 2
    return residual, (1.0 - common / len(target) if len(target) else 0.0)


def _check_layout(seq: SequenceHeader, frame_type: int, chunks: list[tuple[bytes, bytes]]
                  ) -> None:
    """A frame's chunks are the ones frame_layout() says its decoder reads, in that order (the
    decoder would reject the stream otherwise, so a mismatch is a bug here)."""
    want = (ids.CHUNK_FRAME_HEADER,) + frame_layout(seq, frame_type)
    got = tuple(ctype for ctype, _ in chunks)
    if got != want:
        raise RuntimeError(f"encoder bug: a {ids.FRAME_TYPE_NAMES[frame_type]} frame's chunks "
                           f"{b' '.join(got).decode()} differ from its layout "
                           f"{b' '.join(want).decode()}")


def _report(i, ftype, points, npts, chunks) -> FrameReport:
    r = FrameReport(i, ftype, points, npts)
    for ctype, payload in chunks:
        k = COMPONENT_NAMES.get(ctype, "other")
        r.bytes[k] = r.bytes.get(k, 0) + len(payload) + ids.CHUNK_OVERHEAD
    return r


def _no_worse_than_still(ref: ReferencePredictor, motion: np.ndarray, target: np.ndarray,
                         depth: int, steps: tuple[int, int] | None) -> np.ndarray:
    """`motion` (searched from the frame's skeleton) unless the reference predicts the frame
    better undeformed: a bad skeleton (an extracted one that failed) must not cost bits.
    Then the better of no deformation and the motion searched from it (the reference's own
    skeleton taken for the frame's)."""
    codes = target_codes(target, depth)
    if residual_count(ref.predict(identity_transforms())[0], codes) >= residual_count(
            ref.predict(motion)[0], codes):
        return motion
    return _without_skeleton(ref, target, depth, steps, codes)


def _without_skeleton(ref: ReferencePredictor, target: np.ndarray, depth: int,
                      steps: tuple[int, int] | None, codes: np.ndarray | None = None
                      ) -> np.ndarray:
    """The better of no deformation and the motion searched from the reference's own skeleton
    (taken for the frame's): a frame whose skeleton is unusable, or worse than none."""
    codes = target_codes(target, depth) if codes is None else codes
    still = identity_transforms()
    alt = estimate_motion(ref.voxels, ref.joints_q, target, ref.joints_q, depth, skin=ref.skin,
                          steps=steps)
    return alt if residual_count(ref.predict(alt)[0], codes) < residual_count(
        ref.predict(still)[0], codes) else still


def _block_motion(pred, colours, offsets, depth, block_log2):
    """The prediction moved by its blocks' offsets, and the BLKM payload (empty: none moved)."""
    if not offsets.any() or len(offsets) > MAX_MOTION_BLOCKS:
        return pred, colours, b""
    moved, moved_colours = apply_block_motion(pred, colours, offsets, block_log2, depth)
    return moved, moved_colours, write_block_motion(offsets, block_log2, RADIUS)


def _check_budget(i: int, points: int, geometry_bytes: int, prediction_points: int) -> None:
    if points > point_budget(geometry_bytes, prediction_points):
        raise InputError(f"frame {i}: {points} points in {geometry_bytes} bytes of geometry is "
                         "beyond the format's point budget (docs/bitstream.md §9)")

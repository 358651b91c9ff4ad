"""Reading .spc streams: sequential (streaming) or random access through the frame index.

Decoder side: imports only numpy/numba code (no encoder module, scipy, open3d or trimesh).
"""
from __future__ import annotations

import copy
import io
import threading
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable, Iterator

import numpy as np

from .attributes import colour_syntax
from .attributes.carry import carry_colours
from .attributes.colour_decoder import decode_colours
from .attributes.fast_colour_decoder import decode_fast_colours, fast_colour_description
from .bitstream import ids
from .bitstream.container import Chunk, ChunkReader
from .bitstream.syntax import (FrameHeader, FrameIndex, IndexEntry, SequenceHeader,
                               read_end, read_frame_header, read_frame_index,
                               read_sequence_header)
from .errors import (BitstreamError, CorruptStreamError, InputError, LimitExceededError,
                     PccodecError, TruncatedStreamError)
from .geometry.octree_common import GeometryState
from .geometry.fast_decoder import decode_fast_geometry
from .geometry.octree_decoder import decode_geometry
from .motion.block_motion import apply_block_motion, block_index
from .motion.motion_syntax import read_block_motion, read_bone_motion, read_key_skeleton
from .motion.predict import posed_joints
from .sequence_common import (COMPONENT_NAMES, COMPONENTS, DecodedFrame, ReferencePredictor,
                              frame_layout, point_budget, reference_reach)
from .morton import morton_codes


def _check_budget(fh: FrameHeader, geometry_bytes: int, prediction_points: int) -> None:
    budget = point_budget(geometry_bytes, prediction_points)
    if fh.num_points > budget:
        raise LimitExceededError(f"frame announces {fh.num_points} points; its {geometry_bytes}-"
                                 f"byte geometry allows at most {budget}", chunk="GEOM",
                                 frame=fh.frame_index)


def _geometry(seq: SequenceHeader, payload: bytes, num_points: int,
              max_depth: int | None = None, prediction: np.ndarray | None = None,
              state: GeometryState | None = None) -> np.ndarray:
    """A GEOM payload's voxels, by the stream's geometry coding (fast-profile.md §2 with
    TOOL_FAST_CODING, geometry-coding.md otherwise)."""
    if seq.tools & ids.TOOL_FAST_CODING:
        return decode_fast_geometry(payload, seq.grid_bits, num_points, prediction=prediction,
                                    max_depth=max_depth)
    return decode_geometry(payload, seq.grid_bits, num_points, max_depth=max_depth,
                           prediction=prediction, state=state)


def _colours(seq: SequenceHeader, voxels: np.ndarray, payload: bytes,
             reference: np.ndarray | None = None, minor: int = ids.VERSION_MINOR) -> np.ndarray:
    """A COLR payload's colours (fast-profile.md §3 with TOOL_FAST_CODING)."""
    if seq.tools & ids.TOOL_FAST_CODING:
        return decode_fast_colours(voxels, payload, seq.grid_bits, reference=reference)
    return decode_colours(voxels, payload, seq.grid_bits, reference=reference, minor=minor)


def _parse_metadata(payload: bytes) -> dict:
    """Informative JSON metadata; anything unreadable is ignored, as for any ancillary chunk."""
    import json
    try:
        obj = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return {}
    return obj if isinstance(obj, dict) else {}


class _Once:
    """A result computed once, by the first thread that asks; later askers wait for it (a
    failure is raised to each of them)."""

    def __init__(self, fn: Callable[[], object]) -> None:
        self._fn: Callable[[], object] | None = fn
        self._lock = threading.Lock()
        self._value: object = None
        self._error: BaseException | None = None

    def get(self):
        with self._lock:
            if self._fn is not None:
                fn, self._fn = self._fn, None
                try:
                    self._value = fn()
                except BaseException as e:  # noqa: BLE001 - handed to every asker
                    self._error = _kept(e)
        if self._error is not None:
            # A copy for each asker: raising the stored object would give it a traceback
            # through this frame, which holds self, which holds it.
            raise copy.copy(self._error) if isinstance(self._error, PccodecError) \
                else self._error
        return self._value


def _kept(e: BaseException) -> BaseException:
    """An exception to store: a typed stream error loses its traceback, and the exception it
    was raised while handling, whose frames would hold this frame's arrays and, through the
    storing object, form a reference cycle that keeps them until the garbage collector runs
    (a decoder fed many bad streams grew)."""
    if not isinstance(e, PccodecError):
        return e
    e.__context__ = e.__cause__ = None
    return e.with_traceback(None)


def _run_now(job: Callable[[], DecodedFrame]) -> Future:
    try:
        return _done(job())
    except PccodecError as e:
        return _failed(e)


def _done(frame: DecodedFrame) -> Future:
    f: Future = Future()
    f.set_result(frame)
    return f


def _failed(error: Exception) -> Future:
    f: Future = Future()
    f.set_exception(_kept(error))
    return f


@contextmanager
def _frame_errors(frame: int) -> Iterator[None]:
    """Label a bitstream error with the frame being decoded when it does not say."""
    try:
        yield
    except BitstreamError as e:
        if e.frame is None:
            e.frame = frame
        raise


@dataclass
class _KeyState:
    index: int
    decoded: _Once | None                      # -> (voxels, colours, ReferencePredictor);
                                               # None once no later frame may name it
    prev_motion: np.ndarray | None = None     # last decoded bone motion of this GOP
    motion_frame: int = -1                     # the frame prev_motion belongs to
    # TOOL_PREVIOUS_REFERENCE: the same for the latest predicted frames of the GOP that a later
    # frame may still name (the last one; the last two with TOOL_INTERLEAVED_REFERENCE).
    recent: dict[int, _Once] = field(default_factory=dict)


@dataclass
class FrameChunks:
    header: FrameHeader
    chunks: dict[bytes, Chunk]
    offset: int
    size: int

    header_chunk_size: int

    def component_bytes(self) -> dict[str, int]:
        out = dict.fromkeys(COMPONENTS, 0)
        out["other"] = self.header_chunk_size
        for c in self.chunks.values():
            out[COMPONENT_NAMES.get(c.type, "other")] += c.size
        return out


MAX_FRAME_THREADS = 64


class SpcReader:
    """A .spc stream. `len()`, iteration (front to back), `reader[i]` (random access through
    the frame index), `reader.fps`, `reader.header`, `reader.frame_info(i)`.

    threads > 1: iteration decodes up to that many frames at once (key frames, and the
    predicted frames of a GOP once its key frame is decoded), with the same output. Memory
    grows by about one frame decoder (~300 MB for a 780k-point frame) per extra thread. A
    stream whose frames are predicted from the frame before (TOOL_PREVIOUS_REFERENCE) decodes
    one frame at a time whatever `threads` says; interleaved (TOOL_INTERLEAVED_REFERENCE),
    its two chains decode at once."""

    def __init__(self, source: str | Path | BinaryIO | bytes, max_depth: int | None = None,
                 threads: int = 1):
        if isinstance(source, (bytes, bytearray)):
            self._f: BinaryIO = io.BytesIO(source)
            self._owned = True
        elif isinstance(source, (str, Path)):
            try:
                self._f = open(source, "rb")
            except OSError as e:
                raise InputError(f"{source}: cannot open: {e.strerror}") from None
            self._owned = True
        else:
            self._f, self._owned = source, False
        self._reader = ChunkReader(self._f)
        first = self._reader.next()
        # SHDR is the first chunk: an ancillary chunk before it (which the chunk reader skips
        # if unknown) is as wrong as a critical one (docs/bitstream.md §1).
        if (first is None or first.type != ids.CHUNK_SEQUENCE_HEADER
                or first.offset != ids.FILE_HEADER_SIZE):
            raise CorruptStreamError("stream does not start with a sequence header",
                                     offset=ids.FILE_HEADER_SIZE)
        self.header: SequenceHeader = read_sequence_header(first.payload, first.offset + 8,
                                                           self._reader.version[1])
        if max_depth is not None and not 0 <= max_depth:
            raise InputError("max_depth must be >= 0")
        if not 1 <= threads <= MAX_FRAME_THREADS:
            raise InputError(f"threads must be 1..{MAX_FRAME_THREADS}")
        self.threads = threads
        self.max_depth = None if max_depth is None or max_depth >= self.header.grid_bits \
            else max_depth
        self.metadata: dict = {}
        self._frames_start = self._reader.pos
        nxt = self._reader.next()
        if nxt is not None and nxt.type == ids.CHUNK_METADATA:
            self.metadata = _parse_metadata(nxt.payload)
            self._frames_start = self._reader.pos
        self._reader.seek(self._frames_start)
        self._index: FrameIndex | None = None
        self._key: _KeyState | None = None
        self._load_index()

    # --- index ---------------------------------------------------------------------------
    def _file_size(self) -> int | None:
        try:
            pos = self._f.tell()
            self._f.seek(0, io.SEEK_END)
            size = self._f.tell()
            self._f.seek(pos)
            return size
        except (OSError, ValueError):
            return None

    def _load_index(self) -> None:
        """Read the index through the SEND trailer when the stream is complete and seekable;
        otherwise frames are found by scanning (a stream still arriving)."""
        size = self._file_size()
        if size is None or size < self._frames_start + ids.END_CHUNK_SIZE:
            return
        # Peek first: the tail of a cut stream is arbitrary bytes, not a chunk to reject.
        self._f.seek(size - ids.END_CHUNK_SIZE)
        if self._f.read(8) != ids.CHUNK_END + (ids.END_CHUNK_SIZE - ids.CHUNK_OVERHEAD
                                              ).to_bytes(4, "little"):
            self._reader.seek(self._frames_start)
            return
        self._reader.seek(size - ids.END_CHUNK_SIZE)
        try:
            end = self._reader.next()
            if end is None or end.type != ids.CHUNK_END:
                return
            idx_off = read_end(end.payload, end.offset + 8)
            if not self._frames_start <= idx_off < end.offset:
                raise CorruptStreamError("end chunk points outside the stream", offset=end.offset)
            self._reader.seek(idx_off)
            c = self._reader.next()
            if c is None or c.type != ids.CHUNK_FRAME_INDEX:
                raise CorruptStreamError("end chunk does not point at the frame index",
                                         offset=idx_off)
            self._index = read_frame_index(c.payload, c.offset + 8, size)
        finally:
            self._reader.seek(self._frames_start)
        if len(self._index.entries) != self.header.frame_count:
            raise CorruptStreamError("frame index and sequence header disagree on frame count")

    def frame_name(self, i: int) -> str:
        """The input file name of frame i when the encoder recorded it, else frame_NNNNNN.ply."""
        names = self.metadata.get("frame_names")
        if isinstance(names, list) and len(names) == len(self) and isinstance(names[i], str):
            name = names[i].replace("/", "_").replace("\\", "_")
            if name and not name.startswith("."):
                return name
        return f"frame_{i:06d}.ply"

    @property
    def version(self) -> tuple[int, int]:
        """(major, minor) of the stream."""
        return self._reader.version

    @property
    def fps(self) -> float:
        return self.header.fps

    def __len__(self) -> int:
        return self.header.frame_count

    @property
    def index(self) -> list[IndexEntry] | None:
        return None if self._index is None else list(self._index.entries)

    # --- chunk grouping --------------------------------------------------------------------
    def _read_frame_chunks(self, expect_index: int) -> FrameChunks:
        c = self._reader.next()
        if c is None:
            raise TruncatedStreamError(f"stream ends before frame {expect_index}",
                                       offset=self._reader.pos)
        if c.type != ids.CHUNK_FRAME_HEADER:
            raise CorruptStreamError(f"expected a frame header, found {c.name}", offset=c.offset,
                                     frame=expect_index)
        fh = read_frame_header(c.payload, c.offset + 8, self.header)
        if fh.frame_index != expect_index:
            raise CorruptStreamError(f"frame header says frame {fh.frame_index}",
                                     offset=c.offset, frame=expect_index)
        chunks: dict[bytes, Chunk] = {}
        for ctype in frame_layout(self.header, fh.frame_type):
            nxt = self._reader.next()
            while nxt is not None and nxt.type == ids.CHUNK_METADATA:
                nxt = self._reader.next()
            if nxt is None:
                raise TruncatedStreamError(f"frame ends before its {ctype.decode()} chunk",
                                           offset=self._reader.pos, frame=fh.frame_index)
            if nxt.type != ctype:
                raise CorruptStreamError(f"expected chunk {ctype.decode()}, found {nxt.name}",
                                         offset=nxt.offset, frame=fh.frame_index)
            chunks[ctype] = nxt
        return FrameChunks(fh, chunks, c.offset, self._reader.pos - c.offset, c.size)

    # --- decoding --------------------------------------------------------------------------
    # A frame is decoded in two steps. _prepare runs in stream order: it checks the frame
    # against the GOP, reads the (tiny, time-differential) bone motion and returns a job for
    # the heavy part (octree, colour, skinning). The job depends only on the frame's own
    # chunks and on its key frame, so with frame threads the jobs of several frames run at
    # once (as dav1d's frame threads do); without, _decode runs each job at once.
    def _decode(self, fc: FrameChunks) -> DecodedFrame:
        return self._prepare(fc)()

    def _prepare(self, fc: FrameChunks) -> Callable[[], DecodedFrame]:
        fh = fc.header
        with _frame_errors(fh.frame_index):
            job = (self._prepare_key(fc) if fh.frame_type == ids.FRAME_KEY
                   else self._prepare_predicted(fc))

        def run() -> DecodedFrame:
            with _frame_errors(fh.frame_index):
                return job()
        return run

    def _prepare_key(self, fc: FrameChunks) -> Callable[[], DecodedFrame]:
        fh, seq = fc.header, self.header
        g = fc.chunks[ids.CHUNK_GEOMETRY]
        _check_budget(fh, len(g.payload), 0)
        full = self.max_depth is None or seq.tools & ids.TOOL_PREDICTED_FRAMES
        joints = None
        if ids.CHUNK_SKELETON in fc.chunks:
            joints = read_key_skeleton(fc.chunks[ids.CHUNK_SKELETON].payload, seq.grid_bits)

        carry = seq.tools & ids.TOOL_CONTEXT_CARRY

        def decode() -> tuple[np.ndarray, np.ndarray | None, ReferencePredictor | None]:
            gstate = GeometryState() if carry else None
            voxels = _geometry(seq, g.payload, fh.num_points,
                               max_depth=None if full else self.max_depth, state=gstate)
            colours = None
            if seq.has_colour and full:
                colours = _colours(seq, voxels, fc.chunks[ids.CHUNK_COLOUR].payload,
                                   minor=self.version[1])
            predictor = None
            if seq.tools & ids.TOOL_PREDICTED_FRAMES:
                predictor = ReferencePredictor(voxels, colours, joints, seq.grid_bits, gstate)
            return voxels, colours, predictor

        key = _Once(decode)
        if seq.tools & ids.TOOL_PREDICTED_FRAMES:
            self._key = _KeyState(fh.frame_index, key, motion_frame=fh.frame_index)

        def finish() -> DecodedFrame:
            voxels, colours, _ = key.get()
            return self._finish(fh, voxels, colours, full, joints)
        return finish

    def _prepare_predicted(self, fc: FrameChunks) -> Callable[[], DecodedFrame]:
        fh, seq = fc.header, self.header
        key = self._key
        chained = bool(seq.tools & ids.TOOL_PREVIOUS_REFERENCE)
        reach = reference_reach(seq.tools)
        if key is not None and fh.ref_index == key.index and key.decoded is not None:
            reference = key.decoded
        elif (key is not None and fh.frame_index - fh.ref_index <= reach
              and fh.ref_index in key.recent):
            reference = key.recent[fh.ref_index]
        else:
            raise CorruptStreamError(
                f"predicted frame refers to frame {fh.ref_index}, which is " + (
                    "not the current key frame" if not chained
                    else "neither the current key frame nor the frame before it" if reach == 1
                    else "not one of the two frames before it in its GOP"))
        if reach == 2 and fh.frame_index - key.index >= 2:
            # Interleaved, a frame names one of the two before it: no later frame can name the
            # key frame, so its state (61 MiB with context carry) goes once its users are done.
            key.decoded = None
        if ids.CHUNK_BONE_MOTION in fc.chunks and key.motion_frame != fh.frame_index - 1:
            raise CorruptStreamError("predicted frames of a GOP must be decoded in order")
        motion = self._read_motion(fc)
        joints = None
        if ids.CHUNK_SKELETON in fc.chunks:
            joints = read_key_skeleton(fc.chunks[ids.CHUNK_SKELETON].payload, seq.grid_bits)

        def decode_state() -> tuple[np.ndarray, np.ndarray | None, ReferencePredictor | None]:
            predictor = reference.get()[2]
            pred_voxels, pred_colours = predictor.predict(motion)
            if ids.CHUNK_BLOCK_MOTION in fc.chunks:
                blk = fc.chunks[ids.CHUNK_BLOCK_MOTION]
                blocks: dict[int, tuple[int, np.ndarray]] = {}   # numbered once, used twice
                try:
                    log2, offsets = read_block_motion(blk.payload, lambda b: blocks.setdefault(
                        b, block_index(pred_voxels, b))[0])
                except CorruptStreamError as e:
                    raise CorruptStreamError(str(e), offset=blk.offset,
                                             frame=fh.frame_index) from None
                if log2:
                    pred_voxels, pred_colours = apply_block_motion(
                        pred_voxels, pred_colours, offsets, log2, seq.grid_bits, blocks[log2])
            _check_budget(fh, len(fc.chunks[ids.CHUNK_GEOMETRY].payload), len(pred_voxels))
            # TOOL_CONTEXT_CARRY: the coder goes on from where the reference's payload ended.
            gstate = predictor.start_state() if seq.tools & ids.TOOL_CONTEXT_CARRY else None
            voxels = _geometry(seq, fc.chunks[ids.CHUNK_GEOMETRY].payload, fh.num_points,
                               prediction=pred_voxels, state=gstate)
            colours = None
            if seq.has_colour:
                ref = carry_colours(voxels, pred_voxels, pred_colours)
                colours = _colours(seq, voxels, fc.chunks[ids.CHUNK_COLOUR].payload,
                                   reference=ref, minor=self.version[1])
            # With TOOL_PREVIOUS_REFERENCE this frame, with its own skeleton, may be the next
            # frame's reference.
            return (voxels, colours, ReferencePredictor(voxels, colours, joints, seq.grid_bits,
                                                        gstate) if chained else None)

        state = _Once(decode_state)
        if chained:                     # the next frames may be predicted from this one
            key.recent[fh.frame_index] = state
            for j in [j for j in key.recent if j <= fh.frame_index - reach]:
                del key.recent[j]

        def decode() -> DecodedFrame:
            voxels, colours, _ = state.get()
            shown = joints
            if shown is None and motion is not None:
                ref = reference.get()[2]
                if ref.joints_q is not None:
                    shown = posed_joints(ref.joints_q, motion)
            return self._finish(fh, voxels, colours, True, shown)
        return decode

    def _finish(self, fh: FrameHeader, voxels: np.ndarray, colours: np.ndarray | None,
                full: bool, joints: np.ndarray | None) -> DecodedFrame:
        seq = self.header
        if self.max_depth is None:
            return DecodedFrame(fh.frame_index, fh.frame_type, fh.pts, voxels, colours,
                                seq.grid_bits, seq, joints)
        if full:            # decoded in full (a predicted stream): coarsen afterwards
            shift = seq.grid_bits - self.max_depth
            voxels = np.unique(voxels >> shift, axis=0)
            voxels = voxels[np.argsort(morton_codes(voxels), kind="stable")]
        return DecodedFrame(fh.frame_index, fh.frame_type, fh.pts, voxels, None,
                            self.max_depth, seq, joints)

    # --- public access ---------------------------------------------------------------------
    def __iter__(self) -> Iterator[DecodedFrame]:
        return self.frames()

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[DecodedFrame]:
        """Frames start .. stop-1 in order. Decoding begins at the nearest key frame at or
        before `start` (found through the frame index); with `threads` > 1, up to that many
        frames decode at once. A whole-stream pass also checks the index and end chunks. An
        error found while reading frame i is raised after the frames before it are yielded."""
        n = len(self)
        stop = n if stop is None else max(0, min(stop, n))
        start = max(0, start)
        first = self._key_at_or_before(start) if 0 < start < stop else 0
        whole = first == 0 and stop == n
        self._reader.seek(self._entry(first).offset if first else self._frames_start)
        self._key = None
        seen: list[tuple[int, int, int, int]] = []
        # A GOP whose frames are predicted from the frame before decodes one frame at a time
        # anyway; frame threads would only move each frame to the other core, away from its
        # reference's data (10-15 % slower on loot). Interleaved, two frames decode at once.
        pool = (ThreadPoolExecutor(self.threads, thread_name_prefix="spc-frame")
                if self.threads > 1 and reference_reach(self.header.tools) != 1 else None)
        pending: deque[Future] = deque()
        try:
            for i in range(first, stop):
                try:
                    fc = self._read_frame_chunks(i)
                    seen.append((fc.offset, fc.size, fc.header.frame_type, fc.header.pts))
                    if not whole:
                        self._check_entry(i, seen[-1])
                    job = self._prepare(fc)
                    # A frame before `start` is decoded only if a later one is predicted from
                    # it (its state is computed on first use): interleaved, one chain of two.
                    if i >= start:
                        pending.append(pool.submit(job) if pool else _run_now(job))
                except PccodecError as e:
                    pending.append(_failed(e))
                    break
                while len(pending) > (self.threads if pool else 0):
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
        if whole:
            self._check_tail(seen)

    def _key_at_or_before(self, i: int) -> int:
        entries = self._index.entries if self._index is not None else None
        if entries is None:
            return 0                    # no index (a stream still arriving): scan from the start
        k = i
        while k > 0 and entries[k].frame_type != ids.FRAME_KEY:
            k -= 1
        return k

    def _check_entry(self, i: int, got: tuple[int, int, int, int]) -> None:
        if self._index is None:
            return
        e = self._index.entries[i]
        if got != (e.offset, e.size, e.frame_type, e.pts):
            raise CorruptStreamError("frame index entry disagrees with the frame's chunks",
                                     offset=e.offset, frame=i)

    def _check_tail(self, seen: list[tuple[int, int, int, int]]) -> None:
        """After the last frame: the frame index, matching the frames just read, then the end
        chunk pointing at it, then nothing (docs/bitstream.md §1, §6)."""
        self._read_tail(seen)
        if self._f.read(1):
            raise CorruptStreamError("data after the end chunk", offset=self._reader.pos)

    def _read_tail(self, seen: list[tuple[int, int, int, int]], first: int = 0) -> FrameIndex:
        """The frame index, whose entries from `first` on must be the frames `seen`, and the
        end chunk pointing at it (what follows is the caller's to check: the stream decoder
        judges it only once the input has ended)."""
        c = self._reader.next()
        while c is not None and c.type == ids.CHUNK_METADATA:
            c = self._reader.next()
        if c is None:
            raise TruncatedStreamError("stream ends before its frame index",
                                       offset=self._reader.pos)
        if c.type != ids.CHUNK_FRAME_INDEX:
            raise CorruptStreamError(f"expected the frame index after the last frame, found "
                                     f"{c.name}", offset=c.offset)
        idx = read_frame_index(c.payload, c.offset + 8, c.offset)
        if [(e.offset, e.size, e.frame_type, e.pts) for e in idx.entries[first:]] != seen:
            raise CorruptStreamError("frame index disagrees with the frames", offset=c.offset,
                                     chunk="FIDX")
        end = self._reader.next()
        if end is None:
            raise TruncatedStreamError("stream ends before its end chunk",
                                       offset=self._reader.pos)
        if end.type != ids.CHUNK_END:
            raise CorruptStreamError(f"expected the end chunk, found {end.name}",
                                     offset=end.offset)
        if read_end(end.payload, end.offset + 8) != c.offset:
            raise CorruptStreamError("end chunk does not point at the frame index",
                                     offset=end.offset, chunk="SEND")
        return idx

    def frame_chunks(self, i: int) -> FrameChunks:
        """The chunks of frame i, without decoding them (spc-info)."""
        entry = self._entry(i)
        self._reader.seek(entry.offset)
        fc = self._read_frame_chunks(i)
        self._check_entry(i, (fc.offset, fc.size, fc.header.frame_type, fc.header.pts))
        return fc

    def _entry(self, i: int) -> IndexEntry:
        if self._index is None:
            raise InputError("this stream has no frame index (incomplete file?): "
                             "iterate it front to back instead")
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame {i} out of range (0..{len(self) - 1})")
        return self._index.entries[i % len(self)]

    def __getitem__(self, i: int) -> DecodedFrame:
        i = i % len(self) if -len(self) <= i < 0 else i
        fc = self.frame_chunks(i)
        if fc.header.frame_type == ids.FRAME_PREDICTED and (self.header.tools
                                                            & ids.TOOL_PREVIOUS_REFERENCE):
            # Frame i may need every frame before it in its GOP: unless the reader has just
            # decoded frame i - 1, decode from the key frame on.
            key = self._key
            if (key is not None and key.motion_frame == i - 1
                    and ((fc.header.ref_index == key.index and key.decoded is not None)
                         or fc.header.ref_index in key.recent)):
                return self._decode(fc)
            frames = self.frames(i, i + 1)
            try:
                return next(frames)
            finally:
                frames.close()
        if fc.header.frame_type == ids.FRAME_PREDICTED:
            ref = fc.header.ref_index
            if self._key is None or self._key.index != ref:
                key = self.frame_chunks(ref)
                if key.header.frame_type != ids.FRAME_KEY:
                    raise CorruptStreamError("reference of a predicted frame is not a key frame",
                                             frame=i)
                self._decode(key)
            if self._key.motion_frame != i - 1:
                self._replay_motion(ref, i)
            fc = self.frame_chunks(i)
        return self._decode(fc)

    def _replay_motion(self, ref: int, i: int) -> None:
        """Bone motion is coded against the previous predicted frame of the GOP: decode the
        motion (only) of frames ref+1 .. i-1."""
        self._key.prev_motion, self._key.motion_frame = None, ref
        for j in range(ref + 1, i):
            fc = self.frame_chunks(j)
            if fc.header.frame_type != ids.FRAME_PREDICTED or fc.header.ref_index != ref:
                raise CorruptStreamError("GOP structure is inconsistent", frame=j)
            self._read_motion(fc)

    def _read_motion(self, fc: FrameChunks) -> np.ndarray | None:
        """The frame's bone motion (None without MOTN), read against the GOP's previous one: MOTN
        is differential in stream order, so the GOP's motion state moves on to this frame."""
        key = self._key
        motion = None
        if ids.CHUNK_BONE_MOTION in fc.chunks:
            motion = read_bone_motion(fc.chunks[ids.CHUNK_BONE_MOTION].payload, key.prev_motion,
                                      bool(self.header.tools & ids.TOOL_MOTION_STEPS))
            key.prev_motion = motion
        key.motion_frame = fc.header.frame_index
        return motion

    def frame_info(self, i: int) -> dict:
        fc = self.frame_chunks(i)
        colr = fc.chunks.get(ids.CHUNK_COLOUR)
        return {"index": i, "type": ids.FRAME_TYPE_NAMES[fc.header.frame_type],
                "pts": fc.header.pts, "points": fc.header.num_points,
                "ref": fc.header.ref_index, "offset": fc.offset, "bytes": fc.size,
                **{f"{k}_bytes": v for k, v in fc.component_bytes().items()},
                "colour_coding": None if colr is None else
                fast_colour_description(colr.payload) if self.header.tools & ids.TOOL_FAST_CODING
                else colour_syntax.describe(colr.payload)}

    def close(self) -> None:
        if self._owned:
            self._f.close()

    def __enter__(self) -> "SpcReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

"""Syntax structures of the container, each writer beside its reader, named as in
docs/bitstream.md. Readers validate every field and raise typed errors."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import CorruptStreamError, LimitExceededError, NotSpcError, UnsupportedVersionError
from . import ids
from .byteio import ByteReader, ByteWriter


# --- file_header ---------------------------------------------------------------------------
def write_file_header(major: int = ids.VERSION_MAJOR, minor: int = ids.VERSION_MINOR) -> bytes:
    w = ByteWriter()
    w.raw(ids.MAGIC)
    w.u8(major)
    w.u8(minor)
    w.u16(0)
    return w.getvalue()


def read_file_header(data: bytes) -> tuple[int, int]:
    if len(data) < len(ids.MAGIC) or data[:len(ids.MAGIC)] != ids.MAGIC:
        raise NotSpcError("not a .spc stream (wrong magic)", offset=0)
    r = ByteReader(data[len(ids.MAGIC):], len(ids.MAGIC))
    major, minor, reserved = r.u8(), r.u8(), r.u16()
    r.check("file header")
    if major != ids.VERSION_MAJOR:
        raise UnsupportedVersionError(
            f"stream is version {major}.{minor}; this decoder reads version {ids.VERSION_MAJOR}.x",
            offset=8)
    if reserved != 0:
        raise CorruptStreamError("file header reserved bits set", offset=10)
    return major, minor


# --- sequence_header (chunk SHDR) ----------------------------------------------------------
@dataclass
class SequenceHeader:
    frame_count: int
    fps_num: int
    fps_den: int
    grid_bits: int
    origin: tuple[float, float, float]
    voxel_size: float
    colour_format: int = ids.COLOUR_NONE
    tools: int = 0
    skeleton_model: int = ids.SKELETON_NONE

    @property
    def fps(self) -> float:
        return self.fps_num / self.fps_den

    @property
    def has_colour(self) -> bool:
        return self.colour_format != ids.COLOUR_NONE


def write_sequence_header(h: SequenceHeader) -> bytes:
    w = ByteWriter()
    w.u32(h.frame_count)
    w.u32(h.fps_num)
    w.u32(h.fps_den)
    w.u8(h.grid_bits)
    w.u8(h.colour_format)
    w.u8(h.skeleton_model)
    w.u8(0)                                  # reserved
    w.u32(h.tools)
    for c in h.origin:
        w.f64(c)
    w.f64(h.voxel_size)
    return w.getvalue()


def read_sequence_header(payload: bytes, offset: int = 0,
                         minor: int = ids.VERSION_MINOR) -> SequenceHeader:
    r = ByteReader(payload, offset)
    frame_count, fps_num, fps_den = r.u32(), r.u32(), r.u32()
    grid_bits, colour_format, skeleton_model, reserved = r.u8(), r.u8(), r.u8(), r.u8()
    tools = r.u32()
    origin = (r.f64(), r.f64(), r.f64())
    voxel_size = r.f64()
    r.check("sequence header", "SHDR")
    where = {"offset": offset, "chunk": "SHDR"}
    if r.remaining():
        raise CorruptStreamError("sequence header has trailing bytes", **where)
    if reserved or tools & ~ids.TOOLS_KNOWN:
        raise CorruptStreamError("sequence header reserved bits set", **where)
    for tool, first in ids.TOOL_MIN_MINOR.items():
        if tools & tool and minor < first:
            raise CorruptStreamError(f"sequence header tool 0x{tool:x} is unknown in a version "
                                     f"1.{minor} stream (it needs 1.{first})", **where)
    if frame_count > ids.MAX_FRAMES:
        raise LimitExceededError(f"frame_count {frame_count} exceeds {ids.MAX_FRAMES}", **where)
    if fps_num == 0 or fps_den == 0:
        raise CorruptStreamError("frame rate must be a positive rational", **where)
    if grid_bits > ids.MAX_GRID_BITS:
        raise LimitExceededError(f"grid_bits {grid_bits} exceeds {ids.MAX_GRID_BITS}", **where)
    if colour_format not in (ids.COLOUR_NONE, ids.COLOUR_RGB8):
        raise CorruptStreamError(f"unknown colour_format {colour_format}", **where)
    if skeleton_model not in (ids.SKELETON_NONE, ids.SKELETON_STC20):
        raise CorruptStreamError(f"unknown skeleton_model {skeleton_model}", **where)
    if colour_format != ids.COLOUR_NONE and grid_bits == 0:
        # Colour coding needs a grid of at least one bit (docs/colour-coding.md §1).
        raise CorruptStreamError("colour on a grid of 0 bits", **where)
    # The tools bits must agree with the fields they summarise, so that no two decoders can
    # disagree on which chunks a frame carries.
    if (bool(tools & ids.TOOL_COLOUR) != (colour_format != ids.COLOUR_NONE)
            or bool(tools & ids.TOOL_SKELETON_MOTION) != (skeleton_model != ids.SKELETON_NONE)
            or (tools & (ids.TOOL_SKELETON_MOTION | ids.TOOL_GEOMETRY_TOLERANCE
                         | ids.TOOL_BLOCK_MOTION | ids.TOOL_PREVIOUS_REFERENCE
                         | ids.TOOL_CONTEXT_CARRY)
                and not tools & ids.TOOL_PREDICTED_FRAMES)
            or (tools & ids.TOOL_MOTION_STEPS and not tools & ids.TOOL_SKELETON_MOTION)
            or (tools & ids.TOOL_INTERLEAVED_REFERENCE
                and not tools & ids.TOOL_PREVIOUS_REFERENCE)
            or (tools & ids.TOOL_FAST_CODING and tools & ids.TOOL_CONTEXT_CARRY)):
        raise CorruptStreamError(f"sequence header tools 0x{tools:x} disagree with colour_format "
                                 f"{colour_format} / skeleton_model {skeleton_model}", **where)
    if not all(math.isfinite(c) for c in origin) or not (math.isfinite(voxel_size)
                                                         and voxel_size > 0):
        raise CorruptStreamError("origin and voxel_size must be finite, voxel_size > 0", **where)
    return SequenceHeader(frame_count, fps_num, fps_den, grid_bits, origin, voxel_size,
                          colour_format, tools, skeleton_model)


# --- frame_header (chunk FHDR) -------------------------------------------------------------
@dataclass
class FrameHeader:
    frame_index: int
    frame_type: int
    pts: int                 # presentation time in units of fps_den / fps_num seconds
    num_points: int
    ref_index: int           # frame this one is predicted from (itself for a key frame)


def write_frame_header(h: FrameHeader) -> bytes:
    w = ByteWriter()
    w.u32(h.frame_index)
    w.u8(h.frame_type)
    w.u8(0)
    w.u16(0)
    w.u32(h.pts)
    w.u32(h.num_points)
    w.u32(h.ref_index)
    return w.getvalue()


def read_frame_header(payload: bytes, offset: int, seq: SequenceHeader) -> FrameHeader:
    r = ByteReader(payload, offset)
    frame_index, frame_type, res8, res16 = r.u32(), r.u8(), r.u8(), r.u16()
    pts, num_points, ref_index = r.u32(), r.u32(), r.u32()
    r.check("frame header", "FHDR")
    where = {"offset": offset, "chunk": "FHDR", "frame": frame_index}
    if r.remaining():
        raise CorruptStreamError("frame header has trailing bytes", **where)
    if res8 or res16:
        raise CorruptStreamError("frame header reserved bits set", **where)
    if frame_type not in ids.FRAME_TYPE_NAMES:
        raise CorruptStreamError(f"unknown frame_type {frame_type}", **where)
    if num_points > ids.MAX_POINTS_PER_FRAME:
        raise LimitExceededError(f"num_points {num_points} exceeds "
                                 f"{ids.MAX_POINTS_PER_FRAME}", **where)
    if num_points > 1 << (3 * seq.grid_bits):
        raise CorruptStreamError(f"num_points {num_points} exceeds the grid's capacity", **where)
    if frame_type == ids.FRAME_KEY and ref_index != frame_index:
        raise CorruptStreamError("a key frame must reference itself", **where)
    if frame_type == ids.FRAME_PREDICTED and ref_index >= frame_index:
        raise CorruptStreamError("a predicted frame must reference an earlier frame", **where)
    return FrameHeader(frame_index, frame_type, pts, num_points, ref_index)


# --- frame_index (chunk FIDX) and end (chunk SEND) -----------------------------------------
@dataclass
class IndexEntry:
    offset: int              # byte offset of the frame's FHDR chunk
    size: int                # bytes from that offset to the end of the frame's last chunk
    frame_type: int
    pts: int


@dataclass
class FrameIndex:
    entries: list[IndexEntry] = field(default_factory=list)


def write_frame_index(idx: FrameIndex) -> bytes:
    w = ByteWriter()
    w.u32(len(idx.entries))
    for e in idx.entries:
        w.u64(e.offset)
        w.u32(e.size)
        w.u8(e.frame_type)
        w.u32(e.pts)
    return w.getvalue()


INDEX_ENTRY_SIZE = 17


def read_frame_index(payload: bytes, offset: int, file_size: int) -> FrameIndex:
    r = ByteReader(payload, offset)
    n = r.u32()
    where = {"offset": offset, "chunk": "FIDX"}
    if r.overrun or n * INDEX_ENTRY_SIZE != r.remaining():
        raise CorruptStreamError("frame index length does not match its entry count", **where)
    entries = []
    for _ in range(n):
        e = IndexEntry(r.u64(), r.u32(), r.u8(), r.u32())
        if e.frame_type not in ids.FRAME_TYPE_NAMES or e.offset + e.size > file_size:
            raise CorruptStreamError("frame index entry out of range", **where)
        entries.append(e)
    return FrameIndex(entries)


def write_end(index_offset: int) -> bytes:
    w = ByteWriter()
    w.u64(index_offset)
    return w.getvalue()


def read_end(payload: bytes, offset: int) -> int:
    r = ByteReader(payload, offset)
    v = r.u64()
    r.check("end chunk", "SEND")
    if r.remaining():
        raise CorruptStreamError("end chunk has trailing bytes", offset=offset, chunk="SEND")
    return v

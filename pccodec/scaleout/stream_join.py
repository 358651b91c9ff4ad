"""Joining segments into one stream: the head of the first, every segment's frames, and the
frame index and end chunk rebuilt for the whole (docs/bitstream.md §6, docs/scale-out.md).

A segment file is what encode(..., segment=) writes: the file header and sequence header of
the whole stream (the first segment also its `meta` chunk), then its frames, numbered as in
the whole stream, and no `FIDX` / `SEND`. Every chunk is checked (CRC, type) on the way
through, frames must follow each other 0, 1, 2 ... and every segment must carry the same
headers, so a stale or damaged segment file fails the join instead of making a bad stream.
"""
from __future__ import annotations

from pathlib import Path
from typing import BinaryIO, Iterable

from ..bitstream import ids
from ..bitstream.container import ChunkReader, ChunkWriter
from ..bitstream.syntax import (FrameIndex, IndexEntry, read_frame_header, read_sequence_header,
                                write_end, write_frame_index)
from ..errors import BitstreamError, PccodecError


class JoinError(PccodecError):
    """Segment files that do not form one stream (damaged, stale, or out of order)."""


def join_segments(parts: Iterable[Path], out: BinaryIO) -> int:
    """Write the stream the segment files `parts` (in frame order) form to `out`; returns the
    number of frames."""
    writer: ChunkWriter | None = None
    head: tuple[tuple[int, int], bytes] | None = None
    seq = None
    index = FrameIndex()
    for part in parts:
        try:
            with open(part, "rb") as f:
                reader = ChunkReader(f)
                first = reader.next()
                if first is None or first.type != ids.CHUNK_SEQUENCE_HEADER:
                    raise JoinError(f"{part}: does not start with a sequence header")
                if head is None:
                    head = (reader.version, first.payload)
                    seq = read_sequence_header(first.payload, first.offset)
                    writer = ChunkWriter(out, reader.version[1])
                    writer.chunk(first.type, first.payload)
                elif (reader.version, first.payload) != head:
                    raise JoinError(f"{part}: its stream header differs from the first "
                                    "segment's (a segment coded with other settings)")
                open_frame = None
                for c in reader:
                    if c.type in (ids.CHUNK_FRAME_INDEX, ids.CHUNK_END):
                        raise JoinError(f"{part}: a whole stream, not a segment")
                    if c.type == ids.CHUNK_FRAME_HEADER:
                        fh = read_frame_header(c.payload, c.offset, seq)
                        if fh.frame_index != len(index.entries):
                            raise JoinError(f"{part}: frame {fh.frame_index} where frame "
                                            f"{len(index.entries)} was due")
                        open_frame = IndexEntry(writer.pos, 0, fh.frame_type, fh.pts)
                        index.entries.append(open_frame)
                    elif open_frame is None and c.type != ids.CHUNK_METADATA:
                        raise JoinError(f"{part}: chunk {c.name} before its first frame")
                    elif open_frame is None and index.entries:
                        raise JoinError(f"{part}: a stream's meta chunk in a later segment")
                    writer.chunk(c.type, c.payload)
                    if open_frame is not None:
                        open_frame.size = writer.pos - open_frame.offset
        except OSError as e:
            raise JoinError(f"{part}: cannot read: {e.strerror}") from None
        except BitstreamError as e:
            raise JoinError(f"{part}: damaged segment: {e}") from None
    if writer is None:
        raise JoinError("no segments to join")
    if len(index.entries) != seq.frame_count:
        raise JoinError(f"the segments hold {len(index.entries)} frames, the stream "
                        f"{seq.frame_count}")
    idx_off = writer.chunk(ids.CHUNK_FRAME_INDEX, write_frame_index(index))
    writer.chunk(ids.CHUNK_END, write_end(idx_off))
    return len(index.entries)

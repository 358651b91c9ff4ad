"""Chunk-level surgery on .spc streams, for building invalid conformance streams and fuzzing.

`split` parses a well-formed stream into its file header and chunks; `join` writes chunks back,
recomputing every CRC (unless a chunk carries a forced one) and, on request, the frame index and
end chunk so that inserted or resized chunks still leave a consistent stream. The field setters
patch one little-endian field of a payload. Tool side: never used by the decoder.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, replace

MAGIC = b"\x89SPC\r\n\x1a\n"
HEADER_SIZE = 12
OVERHEAD = 12                      # type(4) length(4) crc(4)
ENTRY_SIZE = 17                    # FIDX entry: offset u64, size u32, frame_type u8, pts u32


@dataclass
class RawChunk:
    type: bytes
    payload: bytes
    crc: int | None = None         # None: the correct CRC; an int: written as is
    length: int | None = None      # None: len(payload); an int: a lying length field

    def encode(self) -> bytes:
        crc = zlib.crc32(self.payload, zlib.crc32(self.type)) if self.crc is None else self.crc
        length = len(self.payload) if self.length is None else self.length
        return self.type + struct.pack("<I", length) + self.payload + struct.pack("<I", crc)


def split(stream: bytes) -> tuple[bytes, list[RawChunk]]:
    """File header and chunks of a well-formed stream (ValueError otherwise)."""
    if len(stream) < HEADER_SIZE or stream[:8] != MAGIC:
        raise ValueError("not a .spc stream")
    pos, chunks = HEADER_SIZE, []
    while pos < len(stream):
        if pos + 8 > len(stream):
            raise ValueError(f"chunk header cut at {pos}")
        (length,) = struct.unpack_from("<I", stream, pos + 4)
        end = pos + 8 + length + 4
        if end > len(stream):
            raise ValueError(f"chunk at {pos} runs past the end")
        chunks.append(RawChunk(stream[pos:pos + 4], stream[pos + 8:pos + 8 + length]))
        pos = end
    return stream[:HEADER_SIZE], chunks


def offsets(header: bytes, chunks: list[RawChunk]) -> list[int]:
    """Byte offset of each chunk when joined."""
    out, pos = [], len(header)
    for c in chunks:
        out.append(pos)
        pos += OVERHEAD + len(c.payload)
    return out


def reindex(header: bytes, chunks: list[RawChunk]) -> list[RawChunk]:
    """Chunks with FIDX and SEND rewritten to match where the frames now are.

    A frame spans its FHDR to its last critical chunk before the next FHDR/FIDX (ancillary
    chunks after that belong to no frame), as the decoder measures it."""
    offs = offsets(header, chunks)
    frames: list[list[int]] = []       # [offset, end] per frame
    for c, off in zip(chunks, offs):
        if c.type == b"FHDR":
            frames.append([off, off + OVERHEAD + len(c.payload)])
        elif c.type in (b"FIDX", b"SEND"):
            break
        elif frames and 65 <= c.type[0] <= 90:
            frames[-1][1] = off + OVERHEAD + len(c.payload)
    out = list(chunks)
    fidx_at = next(k for k, c in enumerate(out) if c.type == b"FIDX")
    old = out[fidx_at].payload
    (n,) = struct.unpack_from("<I", old, 0)
    body = bytearray(struct.pack("<I", n))
    for k in range(n):
        _, _, ftype, pts = struct.unpack_from("<QIBI", old, 4 + ENTRY_SIZE * k)
        start, end = frames[k]
        body += struct.pack("<QIBI", start, end - start, ftype, pts)
    out[fidx_at] = replace(out[fidx_at], payload=bytes(body))
    send_at = next(k for k, c in enumerate(out) if c.type == b"SEND")
    out[send_at] = replace(out[send_at], payload=struct.pack("<Q", offs[fidx_at]))
    return out


def join(header: bytes, chunks: list[RawChunk], fix_index: bool = False) -> bytes:
    if fix_index:
        chunks = reindex(header, chunks)
    return header + b"".join(c.encode() for c in chunks)


def find(chunks: list[RawChunk], ctype: bytes, nth: int = 0) -> int:
    """Position in `chunks` of the nth chunk of this type."""
    hits = [k for k, c in enumerate(chunks) if c.type == ctype]
    if nth >= len(hits):
        raise ValueError(f"no chunk {ctype!r} number {nth}")
    return hits[nth]


def set_field(payload: bytes, offset: int, fmt: str, value) -> bytes:
    """payload with the little-endian field `fmt` (struct code) at `offset` set to value."""
    b = bytearray(payload)
    struct.pack_into("<" + fmt, b, offset, value)
    return bytes(b)


# Field offsets of the fixed-size structures (docs/bitstream.md §3, §4).
SHDR = {"frame_count": (0, "I"), "fps_num": (4, "I"), "fps_den": (8, "I"), "grid_bits": (12, "B"),
        "colour_format": (13, "B"), "skeleton_model": (14, "B"), "reserved": (15, "B"),
        "tools": (16, "I"), "origin_x": (20, "d"), "voxel_size": (44, "d")}
FHDR = {"frame_index": (0, "I"), "frame_type": (4, "B"), "reserved8": (5, "B"),
        "reserved16": (6, "H"), "pts": (8, "I"), "num_points": (12, "I"), "ref_index": (16, "I")}


def patch(chunk: RawChunk, table: dict, name: str, value) -> RawChunk:
    off, fmt = table[name]
    return replace(chunk, payload=set_field(chunk.payload, off, fmt, value))


def fix_crcs(stream: bytes) -> bytes:
    """Recompute the CRC of every chunk that can be walked (lengths permitting); the rest of
    the bytes are kept. Lets a fuzzer's mutations get past the CRC to the payload decoders."""
    if len(stream) < HEADER_SIZE:
        return stream
    b = bytearray(stream)
    pos = HEADER_SIZE
    while pos + 8 <= len(b):
        (length,) = struct.unpack_from("<I", b, pos + 4)
        end = pos + 8 + length
        if end + 4 > len(b):
            break
        crc = zlib.crc32(bytes(b[pos + 8:end]), zlib.crc32(bytes(b[pos:pos + 4])))
        struct.pack_into("<I", b, end, crc)
        pos = end + 4
    return bytes(b)

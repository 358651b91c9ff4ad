"""Chunks: type(4) length(u32) payload crc32(u32 over type and payload).

The reader works front to back on any binary file object, so a stream can be decoded while it is
still arriving; it never allocates more than the bytes it has actually received.
"""
from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass
from typing import BinaryIO, Iterator

from ..errors import CorruptStreamError, LimitExceededError, TruncatedStreamError
from . import ids
from .syntax import read_file_header, write_file_header


@dataclass
class Chunk:
    type: bytes
    payload: bytes
    offset: int              # absolute offset of the chunk's type field

    @property
    def name(self) -> str:
        return self.type.decode("ascii")

    @property
    def size(self) -> int:
        return ids.CHUNK_OVERHEAD + len(self.payload)


class ChunkWriter:
    def __init__(self, f: BinaryIO, minor: int = ids.MINOR_BASE) -> None:
        self._f = f
        self.pos = 0
        self._write(write_file_header(minor=minor))

    def _write(self, b: bytes) -> None:
        self._f.write(b)
        self.pos += len(b)

    def chunk(self, ctype: bytes, payload: bytes) -> int:
        """Write one chunk; returns its offset."""
        if len(payload) > ids.MAX_CHUNK_SIZE:
            raise LimitExceededError(f"chunk {ctype!r} of {len(payload)} bytes is too large")
        off = self.pos
        crc = zlib.crc32(payload, zlib.crc32(ctype))
        self._write(ctype + struct.pack("<I", len(payload)) + payload + struct.pack("<I", crc))
        return off


class ChunkReader:
    """Reads the file header, then yields chunks; skips unknown ancillary chunks."""

    def __init__(self, f: BinaryIO) -> None:
        self._f = f
        try:
            self._size: int | None = os.fstat(f.fileno()).st_size
        except (AttributeError, OSError, ValueError):
            self._size = None
        head = f.read(ids.FILE_HEADER_SIZE)
        if len(head) < ids.FILE_HEADER_SIZE:
            if head != ids.MAGIC[:len(head)] or not head:
                read_file_header(head)        # raises NotSpcError
            raise TruncatedStreamError("file header is truncated", offset=len(head))
        self.version = read_file_header(head)
        self.pos = ids.FILE_HEADER_SIZE

    def seek(self, offset: int) -> None:
        self._f.seek(offset)
        self.pos = offset

    def _read_exact(self, n: int, what: str) -> bytes:
        # Read in bounded pieces so a lying length field cannot force a huge allocation
        # before the bytes have actually arrived.
        parts, got = [], 0
        while got < n:
            b = self._f.read(min(n - got, 1 << 24))
            if not b:
                raise TruncatedStreamError(f"{what} is truncated", offset=self.pos + got)
            parts.append(b)
            got += len(b)
        return b"".join(parts)

    def next(self) -> Chunk | None:
        """The next chunk, or None at a clean end of file."""
        while True:
            off = self.pos
            head = self._f.read(8)
            if not head:
                return None
            if len(head) < 8:
                raise TruncatedStreamError("chunk header is truncated", offset=off)
            ctype, (length,) = head[:4], struct.unpack("<I", head[4:])
            if not all(65 <= c <= 90 or 97 <= c <= 122 for c in ctype):
                raise CorruptStreamError(f"bad chunk type {ctype!r}", offset=off)
            name = ctype.decode("ascii")
            if length > ids.MAX_CHUNK_SIZE:
                raise LimitExceededError(f"chunk length {length} exceeds {ids.MAX_CHUNK_SIZE}",
                                         offset=off, chunk=name)
            if self._size is not None and off + ids.CHUNK_OVERHEAD + length > self._size:
                raise TruncatedStreamError(f"truncated stream: chunk length {length} points past the end",
                                           offset=off, chunk=name)
            self.pos = off + 8
            payload = self._read_exact(length, f"chunk {name}")
            crc_b = self._read_exact(4, f"chunk {name} CRC")
            self.pos = off + ids.CHUNK_OVERHEAD + length
            if struct.unpack("<I", crc_b)[0] != zlib.crc32(payload, zlib.crc32(ctype)):
                raise CorruptStreamError("CRC mismatch", offset=off, chunk=name)
            if ctype in ids.KNOWN_CHUNKS:
                return Chunk(ctype, payload, off)
            if ids.is_critical(ctype):
                raise CorruptStreamError("unknown critical chunk", offset=off, chunk=name)
            # Unknown ancillary chunk: skipped by rule.

    def __iter__(self) -> Iterator[Chunk]:
        while (c := self.next()) is not None:
            yield c

"""Little-endian field writer and a reader with a sticky error flag (as dav1d's bit reader).

Reading past the end returns zeros and sets `overrun`; the caller checks once per structure
with `check()` and gets a TruncatedStreamError naming the structure.
"""
from __future__ import annotations

import struct

from ..errors import TruncatedStreamError


class ByteWriter:
    def __init__(self) -> None:
        self._b = bytearray()

    def u8(self, v: int) -> None:
        self._b += struct.pack("<B", v)

    def u16(self, v: int) -> None:
        self._b += struct.pack("<H", v)

    def u32(self, v: int) -> None:
        self._b += struct.pack("<I", v)

    def u64(self, v: int) -> None:
        self._b += struct.pack("<Q", v)

    def i32(self, v: int) -> None:
        self._b += struct.pack("<i", v)

    def f64(self, v: float) -> None:
        self._b += struct.pack("<d", v)

    def raw(self, b: bytes) -> None:
        self._b += b

    def getvalue(self) -> bytes:
        return bytes(self._b)


class ByteReader:
    def __init__(self, data: bytes | memoryview, offset: int = 0) -> None:
        self._d = memoryview(data)
        self.pos = 0
        self.base = offset            # absolute offset of data[0], for error messages
        self.overrun = False

    def _take(self, n: int) -> bytes:
        if self.pos + n > len(self._d):
            self.overrun = True
            self.pos = len(self._d)
            return bytes(n)
        b = bytes(self._d[self.pos:self.pos + n])
        self.pos += n
        return b

    def u8(self) -> int:
        return self._take(1)[0]

    def u16(self) -> int:
        return struct.unpack("<H", self._take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self._take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self._take(8))[0]

    def i32(self) -> int:
        return struct.unpack("<i", self._take(4))[0]

    def f64(self) -> float:
        return struct.unpack("<d", self._take(8))[0]

    def remaining(self) -> int:
        return len(self._d) - self.pos

    def check(self, what: str, chunk: str | None = None) -> None:
        if self.overrun:
            raise TruncatedStreamError(f"{what} is truncated", offset=self.base + self.pos,
                                       chunk=chunk)

"""One exception tree for everything pccodec raises on bad input.

Callers catch :class:`PccodecError`; the CLIs turn it into one line and a non-zero exit.
"""
from __future__ import annotations


class PccodecError(Exception):
    """Base of every error pccodec raises on purpose."""


class InputError(PccodecError):
    """Bad user input: a missing or malformed PLY file, a bad option, a frame that does not fit."""


class PlyError(InputError):
    """A PLY file that cannot be read (not PLY, no x/y/z, bad colour type, NaN coordinates...)."""


class SkeletonFileError(InputError):
    """A skeleton JSON file that does not follow docs/skeleton-format.md."""


class BitstreamError(PccodecError):
    """A .spc stream that cannot be decoded. Carries where the problem was found."""

    def __init__(self, message: str, *, offset: int | None = None, chunk: str | None = None,
                 frame: int | None = None) -> None:
        self.message = message
        self.offset = offset
        self.chunk = chunk
        self.frame = frame
        super().__init__(message)

    def __str__(self) -> str:
        # Built on demand, so a caller that learns the frame later can just set `frame`.
        where = [f"frame {self.frame}" if self.frame is not None else None,
                 f"chunk {self.chunk}" if self.chunk is not None else None,
                 f"byte {self.offset}" if self.offset is not None else None]
        where = [w for w in where if w]
        return self.message + (f" ({', '.join(where)})" if where else "")


class NotSpcError(BitstreamError):
    """The file does not start with the .spc magic."""


class UnsupportedVersionError(BitstreamError):
    """A major version this decoder does not implement."""


class TruncatedStreamError(BitstreamError):
    """The stream ends before a structure it announced is complete."""


class CorruptStreamError(BitstreamError):
    """A CRC mismatch, a reserved bit set, or a value outside its legal range."""


class LimitExceededError(BitstreamError):
    """The stream asks for more than the decoder's documented limits allow."""

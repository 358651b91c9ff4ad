"""pccodec: a streaming codec for dynamic point clouds of people.

Decoding needs numpy and numba only: `pccodec.open(path)`, or `pccodec.StreamDecoder()` fed
bytes as they arrive (docs/streaming.md). Encoding: `pccodec.encode(frames,
path, ...)` (loads the encoder modules on first use).
"""
from .errors import BitstreamError, InputError, PccodecError

__version__ = "0.1.0"
__all__ = ["encode", "open", "StreamDecoder", "PccodecError", "BitstreamError", "InputError", "__version__"]


def encode(*args, **kwargs):
    """See pccodec.api.encode."""
    from .api import encode as _encode
    return _encode(*args, **kwargs)


def open(*args, **kwargs):  # noqa: A001 - mirrors builtins.open on purpose
    """See pccodec.api.open."""
    from .api import open as _open
    return _open(*args, **kwargs)


def __getattr__(name: str):
    # Loaded on first use, as open() and encode() are: `import pccodec` stays cheap.
    if name == "StreamDecoder":
        from .stream_decoder import StreamDecoder
        return StreamDecoder
    raise AttributeError(f"module 'pccodec' has no attribute {name!r}")

"""pccodec: a streaming codec for dynamic point clouds of people.

Decoding needs numpy and numba only: `pccodec.open(path)`. Encoding: `pccodec.encode(frames,
path, ...)` (loads the encoder modules on first use).
"""
from .errors import BitstreamError, InputError, PccodecError

__version__ = "0.1.0"
__all__ = ["encode", "open", "PccodecError", "BitstreamError", "InputError", "__version__"]


def encode(*args, **kwargs):
    """See pccodec.api.encode."""
    from .api import encode as _encode
    return _encode(*args, **kwargs)


def open(*args, **kwargs):  # noqa: A001 - mirrors builtins.open on purpose
    """See pccodec.api.open."""
    from .api import open as _open
    return _open(*args, **kwargs)

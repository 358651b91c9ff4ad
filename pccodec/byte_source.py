"""Where a player's bytes come from: a local file or an HTTP(S) URL, read in pieces and
re-positioned for seeking (standard library only, so a player can embed it with the decoder).

An HTTP source asks for the rest of the stream with a `Range: bytes=N-` request when playback
seeks; a server that ignores ranges (status 200) is read from the start and the bytes before N
are skipped, so seeking still works, only slower.
"""
from __future__ import annotations

import http.client
import urllib.error
import urllib.request
from pathlib import Path
from typing import BinaryIO, Protocol

from .errors import InputError

TIMEOUT = 15.0                  # seconds a server may stay silent before playback gives up
SKIP_PIECE = 1 << 16


class ByteSource(Protocol):
    def read(self, n: int) -> bytes: ...
    def seek(self, offset: int) -> None: ...
    def close(self) -> None: ...


def is_url(spec: str) -> bool:
    return spec.startswith(("http://", "https://"))


def open_source(spec: str | Path) -> ByteSource:
    """A file path or an http(s) URL; InputError when it cannot be opened."""
    if isinstance(spec, str) and is_url(spec):
        return HttpSource(spec)
    return FileSource(spec)


class FileSource:
    def __init__(self, path: str | Path) -> None:
        try:
            self._f: BinaryIO = open(path, "rb")
        except OSError as e:
            raise InputError(f"{path}: cannot open: {e.strerror}") from None

    def read(self, n: int) -> bytes:
        return self._f.read(n)

    def seek(self, offset: int) -> None:
        self._f.seek(offset)

    def close(self) -> None:
        self._f.close()


class HttpSource:
    def __init__(self, url: str, timeout: float = TIMEOUT) -> None:
        self.url, self._timeout = url, timeout
        self._resp = None
        self._open(0)

    def _open(self, offset: int) -> None:
        self.close()
        req = urllib.request.Request(self.url, headers={"Range": f"bytes={offset}-"} if offset
                                     else {})
        try:
            resp = urllib.request.urlopen(req, timeout=self._timeout)   # noqa: S310 (http/s only)
        except urllib.error.HTTPError as e:
            if e.code == 416:                   # asked past the end: an empty rest
                self._resp = None
                return
            raise InputError(f"{self.url}: HTTP {e.code} {e.reason}") from None
        except (OSError, http.client.HTTPException, ValueError) as e:
            reason = getattr(e, "reason", e)
            raise InputError(f"{self.url}: cannot fetch: {reason}") from None
        self._resp = resp
        if offset and resp.status != 206:       # the server ignored the range: skip ahead
            left = offset
            while left > 0:
                got = self.read(min(left, SKIP_PIECE))
                if not got:
                    break
                left -= len(got)

    def read(self, n: int) -> bytes:
        if self._resp is None:
            return b""
        try:
            return self._resp.read(n)
        except (OSError, http.client.HTTPException) as e:   # a dropped connection mid-stream
            raise InputError(f"{self.url}: connection lost: {e}") from None

    def seek(self, offset: int) -> None:
        self._open(offset)

    def close(self) -> None:
        if self._resp is not None:
            self._resp.close()
            self._resp = None

"""Where a player's bytes come from: a local file, or an http(s) URL read as it arrives
(seeking re-requests from the offset with an HTTP Range header; a server that ignores Range is
read from the start and the bytes before the offset skipped). Standard library only."""
from __future__ import annotations

import urllib.error
import urllib.request
from pathlib import Path
from typing import BinaryIO

from .errors import InputError

TIMEOUT = 30.0                   # seconds a read may wait for the network


def is_url(source: str | Path) -> bool:
    return str(source).startswith(("http://", "https://"))


class UrlSource:
    """read(n) / seek(offset) / close() over an HTTP resource."""

    def __init__(self, url: str) -> None:
        self.url = url
        self._resp = None
        self._open(0)

    def _open(self, offset: int) -> None:
        self.close()
        req = urllib.request.Request(self.url, headers={"Range": f"bytes={offset}-"}
                                     if offset else {})
        try:
            self._resp = urllib.request.urlopen(req, timeout=TIMEOUT)  # noqa: S310 - http(s) only
            if offset and self._resp.status != 206:          # Range ignored: skip ahead
                left = offset
                while left:
                    got = self._resp.read(min(left, 1 << 16))
                    if not got:
                        break
                    left -= len(got)
        except (urllib.error.URLError, OSError, ValueError) as e:
            raise InputError(f"{self.url}: cannot read: {getattr(e, 'reason', e)}") from None

    def read(self, n: int) -> bytes:
        try:
            return self._resp.read(n)
        except OSError as e:
            raise InputError(f"{self.url}: connection lost: {e}") from None

    def seek(self, offset: int) -> None:
        self._open(offset)

    def close(self) -> None:
        if self._resp is not None:
            self._resp.close()
            self._resp = None


def open_source(source: str | Path) -> BinaryIO | UrlSource:
    """A readable, seekable byte source for a path or an http(s) URL."""
    if is_url(source):
        return UrlSource(str(source))
    try:
        return open(source, "rb")
    except OSError as e:
        raise InputError(f"{source}: cannot open: {e.strerror}") from None

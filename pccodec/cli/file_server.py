"""A one-file HTTP server for spc-play --serve: serves a stream on 127.0.0.1 with byte ranges
(so seeking works over the network path) and, on request, at a limited rate, so a player can
be tried against a link slower than the stream."""
from __future__ import annotations

import http.server
import threading
import time
import urllib.parse
from pathlib import Path

PIECE = 1 << 14


def serve_file(path: Path, rate_mbit: float | None = None) -> tuple[str, http.server.HTTPServer]:
    """Start serving `path` in a daemon thread; returns its URL and the server (shutdown())."""
    data_path = Path(path)
    size = data_path.stat().st_size
    name = urllib.parse.quote(data_path.name)

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args) -> None:       # the player's status line is the output
            pass

        def do_GET(self) -> None:                   # noqa: N802 (http.server's naming)
            if urllib.parse.urlparse(self.path).path != "/" + name:
                self.send_error(404)
                return
            start = _range_start(self.headers.get("Range"))
            if start is not None and start >= size:
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{size}")
                self.end_headers()
                return
            self.send_response(206 if start else 200)
            start = start or 0
            if self.headers.get("Range"):
                self.send_header("Content-Range", f"bytes {start}-{size - 1}/{size}")
            self.send_header("Accept-Ranges", "bytes")
            self.send_header("Content-Type", "application/octet-stream")
            self.send_header("Content-Length", str(size - start))
            self.end_headers()
            with open(data_path, "rb") as f:
                f.seek(start)
                t0, sent = time.perf_counter(), 0
                while piece := f.read(PIECE):
                    try:
                        self.wfile.write(piece)
                    except (BrokenPipeError, ConnectionResetError):   # the player seeked away
                        return
                    sent += len(piece)
                    if rate_mbit:
                        ahead = sent * 8 / (rate_mbit * 1e6) - (time.perf_counter() - t0)
                        if ahead > 0:
                            time.sleep(ahead)

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return f"http://127.0.0.1:{server.server_address[1]}/{name}", server


def _range_start(header: str | None) -> int | None:
    """The N of `bytes=N-` (the only form a player sends); None without a usable range."""
    if not header or not header.startswith("bytes="):
        return None
    first = header[6:].split(",")[0].split("-")[0].strip()
    return int(first) if first.isdigit() else None

"""spc-play over HTTP: a URL plays like the file it serves, seeking asks for byte ranges (or
skips ahead when the server ignores them), and network failures are one typed error."""
import hashlib
import http.server
import json
import threading

import pytest

from pccodec.byte_source import HttpSource
from pccodec.cli import spc_play
from pccodec.cli.file_server import serve_file
from pccodec.conformance import DEFAULT_DIR
from pccodec.errors import InputError
from pccodec.playback import Player

GOPS = DEFAULT_DIR / "valid" / "v1.0-several-gops.spc"


def _digest(frame) -> str:
    return hashlib.sha256(frame.positions.tobytes()).hexdigest()


def _played(source) -> list:
    frames = []         # a clock that stands still: no frame is ever late, none is dropped
    Player(source, lambda f, s: frames.append((f.index, _digest(f))), clock=lambda: 0.0,
           ).run()
    return frames


def test_a_url_plays_the_same_frames_as_its_file():
    url, server = serve_file(GOPS)
    try:
        assert _played(url) == _played(GOPS)
    finally:
        server.shutdown()


def test_range_requests_return_the_tail():
    url, server = serve_file(GOPS)
    data = GOPS.read_bytes()
    try:
        src = HttpSource(url)
        assert src.read(100) == data[:100]
        src.seek(len(data) - 50)
        assert src.read(1000) == data[-50:]
        src.seek(len(data))                         # past the end: empty, not an error
        assert src.read(10) == b""
    finally:
        server.shutdown()


def _no_range_server(data: bytes):
    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *a):
            pass

        def do_GET(self):                          # ignores Range: always the whole file
            self.send_response(200)
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return f"http://127.0.0.1:{server.server_address[1]}/x.spc", server


def test_seeking_without_range_support_skips_ahead():
    data = GOPS.read_bytes()
    url, server = _no_range_server(data)
    try:
        src = HttpSource(url)
        src.seek(1234)
        assert src.read(64) == data[1234:1298]
        shown = []
        player = Player(url, lambda f, s: shown.append(f.index), loop=True, speed=1000.0)

        def present(frame, stride):
            shown.append(frame.index)
            if len(shown) > 2 * len(player.dec):
                player.loop = False

        player._present = present
        assert player.run().loops >= 1 and shown.count(0) >= 2   # loop = seek to frame 0
    finally:
        server.shutdown()


def test_serve_flag_plays_over_the_local_server(capsys):
    assert spc_play.main([str(GOPS), "--serve", "--headless", "--json", "--threads", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["source"].startswith("http://127.0.0.1:") and out["frames_decoded"] > 1


def test_unreachable_and_missing_urls_are_one_line(capsys):
    url, server = serve_file(GOPS)
    server.shutdown()
    server.server_close()                           # nothing listens there now
    assert spc_play.main([url, "--headless"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("spc-play: error:") and "cannot fetch" in err and err.count("\n") == 1
    url, server = serve_file(GOPS)
    try:
        with pytest.raises(InputError, match="HTTP 404"):
            HttpSource(url + "-missing")
    finally:
        server.shutdown()


def test_a_stream_cut_short_by_the_server_is_a_typed_error(tmp_path, capsys):
    cut = tmp_path / "cut.spc"
    cut.write_bytes(GOPS.read_bytes()[:900])
    assert spc_play.main([str(cut), "--serve", "--headless"]) == 1
    assert capsys.readouterr().err.startswith("spc-play: error:")


def test_serve_options_are_checked(capsys):
    assert spc_play.main([str(GOPS), "--serve-rate", "5", "--headless"]) == 1
    assert spc_play.main(["http://127.0.0.1:1/x.spc", "--serve", "--headless"]) == 1
    assert capsys.readouterr().err.count("spc-play: error:") == 2

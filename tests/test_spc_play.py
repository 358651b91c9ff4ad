"""spc-play: headless playback reports what it did; the real window, under Xvfb, shows a person."""
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pccodec.cli import spc_play
from pccodec.conformance import DEFAULT_DIR
from pccodec.playback import Player

PERSON = DEFAULT_DIR / "valid" / "v1.0-predicted-skeleton.spc"     # a synthetic body, 3 frames
GOPS = DEFAULT_DIR / "valid" / "v1.0-several-gops.spc"
LOD = DEFAULT_DIR / "valid" / "v1.0-lod-intra.spc"


def test_headless_json_accounts_for_every_frame(capsys):
    assert spc_play.main([str(GOPS), "--headless", "--json", "--threads", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    import pccodec
    with pccodec.open(GOPS) as r:
        n, bits = len(r), r.header.grid_bits
    assert out["frames_decoded"] == n == out["delivered"] + out["dropped"]
    assert out["delivered"] >= 1 and out["delivered_fps"] > 0
    assert out["level_of_detail"]["decode_depth"] == bits == out["grid_bits"]
    assert out["first_frame_latency"] > 0 and out["cpu_seconds"] > 0


def test_headless_decodes_at_the_level_asked(capsys):
    assert spc_play.main([str(LOD), "--headless", "--json", "--max-depth", "3"]) == 0
    assert json.loads(capsys.readouterr().out)["level_of_detail"]["decode_depth"] == 3


class _Clock:
    """A clock that moves only when the player looks at it or waits: each look costs 0.1 s,
    more than a 30 fps frame interval, so the player falls behind."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 0.1
        return self.t


def test_a_late_decoder_drops_frames_and_the_clock_holds():
    shown = []
    clock = _Clock()

    def idle(seconds):
        clock.t += seconds
        return True

    st = Player(GOPS, lambda f, s: shown.append(f.index), idle, clock=clock).run()
    assert st.dropped > 0 and st.delivered == len(shown)
    assert 0 < st.late < st.delivered      # a stale picture takes a late frame, not every one
    assert shown == sorted(shown) and shown[-1] == st.frames_decoded - 1   # the last is shown


def test_seek_and_loop_through_the_player():
    shown = []
    player = Player(GOPS, lambda f, s: shown.append(f.index), loop=True, speed=100.0)

    def present(frame, stride):
        shown.append(frame.index)
        if len(shown) == 2:
            player.seek_by(-10.0)               # back to the start
        if len(shown) > 12:
            player.loop = False

    player._present = present
    st = player.run()
    assert shown.count(0) >= 2 and st.loops >= 1


def test_bad_input_is_one_line(capsys, tmp_path):
    bad = tmp_path / "cut.spc"
    bad.write_bytes(GOPS.read_bytes()[:900])
    assert spc_play.main([str(bad), "--headless"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("spc-play: error:") and err.count("\n") == 1


def _free_display() -> int:
    for n in range(90, 140):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            return n
    pytest.skip("no free X display number for Xvfb")


def test_window_under_xvfb_shows_a_person(tmp_path):
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("no Xvfb binary (Debian package xvfb; `make test` installs it as root)")
    pytest.importorskip("open3d", reason="open3d (the player's window) does not import here")
    n = _free_display()
    server = subprocess.Popen([xvfb, f":{n}", "-screen", "0", "800x600x24", "-nolisten", "tcp"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            if Path(f"/tmp/.X11-unix/X{n}").exists():
                break
            time.sleep(0.05)
        shot = tmp_path / "shot.png"
        env = dict(os.environ, DISPLAY=f":{n}")
        run = subprocess.run([sys.executable, "-m", "pccodec.cli.spc_play", str(PERSON), "-q",
                              "--json", "--size", "480x480", "--screenshot", str(shot)],
                             env=env, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr[-2000:]
        assert json.loads(run.stdout)["delivered"] >= 1
    finally:
        server.terminate()
        server.wait(timeout=30)
    import open3d as o3d
    img = np.asarray(o3d.io.read_image(str(shot)))[..., :3].astype(int)
    background = np.array([0.08, 0.08, 0.1]) * 255
    drawn = np.abs(img - background).sum(axis=2) > 30
    hud = (img[..., 1] > 150) & (img[..., 0] < 80) & (img[..., 2] < 100)   # the green counter
    body = drawn & ~hud
    assert body.sum() > 500, "the canvas is blank"
    ys, xs = np.nonzero(body)
    top, bottom = np.percentile(ys, 1), np.percentile(ys, 99)
    assert bottom - top > 0.3 * img.shape[0]                # a standing figure, not a speck
    # Two legs: across the lowest fifth of the figure the drawn columns form two runs.
    legs = body[int(bottom - 0.2 * (bottom - top)):int(bottom) + 1].any(axis=0)
    cols = np.convolve(legs.astype(int), np.ones(5, dtype=int), mode="same") > 0
    runs = np.count_nonzero(np.diff(cols.astype(int)) == 1)
    assert runs == 2, f"{runs} column runs where the legs should be"
    # The stream's colours, not a fill colour: the drawn pixels' mean is the last frame's mean.
    import pccodec
    with pccodec.open(PERSON) as r:
        colours = list(r)[-1].colours.astype(float)
    np.testing.assert_allclose(img[body].mean(axis=0), colours.mean(axis=0), atol=25)
    assert img[body].std(axis=0).min() > 10


def test_help(capsys):
    with pytest.raises(SystemExit) as e:
        spc_play.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "usage:" in out and "--headless" in out and "keys:" in out


@pytest.fixture
def http_dir():
    """A local HTTP server (the standard library's, which ignores Range) over the conformance
    streams."""
    import functools
    import http.server
    import threading

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *a):
            pass
    srv = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Quiet, directory=str(GOPS.parent)))
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{srv.server_port}/"
    srv.shutdown()
    srv.server_close()


def test_plays_a_url_as_it_arrives(capsys, http_dir):
    from pccodec.byte_source import UrlSource
    assert spc_play.main([http_dir + GOPS.name, "--headless", "--json", "--threads", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    import pccodec
    with pccodec.open(GOPS) as r:
        assert out["frames_decoded"] == len(r)
    src = UrlSource(http_dir + GOPS.name)
    src.seek(100)                                   # a server without Range: bytes skipped
    assert src.read(10) == GOPS.read_bytes()[100:110]
    src.close()
    assert spc_play.main([http_dir + "missing.spc", "--headless"]) != 0
    err = capsys.readouterr().err
    assert "missing.spc" in err and len(err.strip().splitlines()) == 1

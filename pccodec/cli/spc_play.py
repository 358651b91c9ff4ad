"""spc-play: play a .spc stream in real time in an Open3D window, or headless for benchmarks.

A tool, not part of the decoding path: it imports open3d (window mode only).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ..errors import InputError
from ..motion.skeleton_model import PARENTS
from ..playback import Player
from .common import default_threads, formatter, print_json, run

DESCRIPTION = """\
Play a .spc stream against the clock. The file is fed to pccodec's push decoder in pieces, as
a network would deliver it. A frame that is decoded after its successor is already due is
dropped (not shown), unless the picture has not changed for 0.25 s (then it is shown, and
counted as late: a decoder slower than the stream shows what it can); a window that cannot draw a frame within half a frame interval shows every
second point (then every fourth, ...) until it catches up. The window's title names the keys;
frames/s and the dropped-frame counter are printed on the terminal status line and drawn above
the person.

keys: space pause/resume, right/left seek +/-1 s, L loop on/off, K skeleton on/off, Q/Esc quit

--headless plays to the end without a window (what benchmarks and tests run); with --json it
prints delivered frames/s, dropped and late frames, first-frame latency, CPU seconds and the level of
detail used (the decoded octree depth and the coarsest display stride).
"""
EPILOG = """\
examples:
  spc-play seq.spc --skeleton --loop
  spc-play seq.spc --headless --json
  spc-play seq.spc --max-depth 8          # decode a coarser level of detail
  spc-play http://host:8000/seq.spc --headless --json
"""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="spc-play", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=formatter)
    p.add_argument("input", metavar="IN.spc",
                   help="a .spc file, or an http(s) URL read as it arrives")
    p.add_argument("--headless", action="store_true", help="no window: play to the end")
    p.add_argument("--json", action="store_true", help="print the playback figures as JSON")
    p.add_argument("--loop", action="store_true", help="start again at the end (window)")
    p.add_argument("--skeleton", action="store_true", help="draw the decoded skeleton")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="playback speed (default: %(default)s)")
    p.add_argument("--max-depth", type=int, metavar="D", help="decode at octree level D")
    p.add_argument("--threads", type=int, metavar="N", default=default_threads(),
                   help="frames decoded at once (default: %(default)s)")
    p.add_argument("--screenshot", metavar="PNG",
                   help="window: save the last frame shown to PNG when playback ends")
    p.add_argument("--size", default="960x720", metavar="WxH", help="window size")
    p.add_argument("-q", "--quiet", action="store_true", help="no status line")
    return p


BONES = [(p, j) for j, p in enumerate(PARENTS) if p >= 0]     # skeleton lines, parent to joint


# --- a heads-up counter drawn in the scene (the legacy visualiser has no text) -----------------
_SEGMENTS = {  # seven-segment digits: a b c d e f g
    "0": "abcdef", "1": "bc", "2": "abged", "3": "abgcd", "4": "fgbc", "5": "afgcd",
    "6": "afgedc", "7": "abc", "8": "abcdefg", "9": "abcdfg", ".": "p", " ": "", "/": "bge"}
_SEG_LINES = {"a": ((0, 2), (1, 2)), "b": ((1, 2), (1, 1)), "c": ((1, 1), (1, 0)),
              "d": ((0, 0), (1, 0)), "e": ((0, 0), (0, 1)), "f": ((0, 1), (0, 2)),
              "g": ((0, 1), (1, 1)), "p": ((0.4, 0), (0.6, 0))}


def counter_lines(text: str, origin: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Points and line index pairs drawing `text` (digits, '.', '/', ' ') in the x-y plane."""
    pts, lines = [], []
    for k, ch in enumerate(text):
        for seg in _SEGMENTS.get(ch, ""):
            for (x, y) in _SEG_LINES[seg]:
                pts.append(origin + size * np.array([k * 1.6 + x, y, 0.0]) / 2)
            lines.append((len(pts) - 2, len(pts) - 1))
    return np.array(pts or [origin], dtype=np.float64), np.array(lines or [(0, 0)], dtype=np.int32)


def _window(args, width: int, height: int) -> int:
    import open3d as o3d

    vis = o3d.visualization.VisualizerWithKeyCallback()
    if not vis.create_window("spc-play — space pause, ←/→ seek, L loop, K skeleton, Q quit",
                             width, height):
        raise InputError("cannot open a window (no display? try --headless)")
    cloud, bones, hud = o3d.geometry.PointCloud(), o3d.geometry.LineSet(), o3d.geometry.LineSet()
    shown = {"first": True, "skeleton": args.skeleton, "quit": False}
    box: dict[str, np.ndarray] = {}
    player: Player

    def present(frame, stride: int) -> None:
        pts = frame.positions[::stride]
        cloud.points = o3d.utility.Vector3dVector(pts)
        if frame.colours is not None:
            cloud.colors = o3d.utility.Vector3dVector(frame.colours[::stride] / 255.0)
        else:
            cloud.paint_uniform_color((0.55, 0.6, 0.7))
        joints = frame.joints if shown["skeleton"] else None
        if joints is not None:
            bones.points = o3d.utility.Vector3dVector(joints)
            bones.lines = o3d.utility.Vector2iVector(BONES)
            bones.paint_uniform_color((1.0, 0.1, 0.1))
        else:
            bones.points, bones.lines = o3d.utility.Vector3dVector(), o3d.utility.Vector2iVector()
        if not box and len(pts):
            box["lo"], box["hi"] = pts.min(axis=0), pts.max(axis=0)
        st = player.stats
        if box:
            span = float(np.max(box["hi"] - box["lo"]))
            text = f"{player.rate_now():.1f} {st.dropped}"
            hp, hl = counter_lines(text, np.array([box["lo"][0], box["hi"][1] + 0.05 * span,
                                                   box["hi"][2]]), 0.06 * span)
            hud.points, hud.lines = o3d.utility.Vector3dVector(hp), o3d.utility.Vector2iVector(hl)
            hud.paint_uniform_color((0.1, 0.9, 0.2))
        if shown["first"]:
            for g in (cloud, bones, hud):
                vis.add_geometry(g, reset_bounding_box=g is cloud)
            vis.get_render_option().background_color = np.array([0.08, 0.08, 0.1])
            vis.get_render_option().point_size = 2.0
            shown["first"] = False
        else:
            for g in (cloud, bones, hud):
                vis.update_geometry(g)
        vis.poll_events()
        vis.update_renderer()
        if not args.quiet:
            print(f"\rframe {frame.index:5d}  {player.rate_now():5.1f} frames/s  "
                  f"dropped {st.dropped}  1/{stride} points   ", end="", file=sys.stderr,
                  flush=True)

    def idle(seconds: float) -> bool:
        import time
        end = time.perf_counter() + max(seconds, 0.0)
        while True:
            if not vis.poll_events() or shown["quit"]:
                return False
            vis.update_renderer()
            left = end - time.perf_counter()
            if left <= 0:
                return True
            time.sleep(min(left, 0.01))

    player = Player(args.input, present, idle, loop=args.loop, speed=args.speed,
                    max_depth=args.max_depth, threads=args.threads)

    def key(fn):
        def cb(_vis):
            fn()
            return False
        return cb

    def toggle(name):
        shown[name] = not shown[name]

    def flip_loop():
        player.loop = not player.loop

    vis.register_key_callback(ord(" "), key(player.pause))
    vis.register_key_callback(262, key(lambda: player.seek_by(1.0)))     # GLFW right
    vis.register_key_callback(263, key(lambda: player.seek_by(-1.0)))    # GLFW left
    vis.register_key_callback(ord("L"), key(flip_loop))
    vis.register_key_callback(ord("K"), key(lambda: toggle("skeleton")))
    vis.register_key_callback(ord("Q"), key(lambda: toggle("quit")))
    vis.register_key_callback(256, key(lambda: toggle("quit")))          # Esc
    try:
        stats = player.run()
        if args.screenshot and not shown["first"]:
            vis.poll_events()
            vis.update_renderer()
            vis.capture_screen_image(args.screenshot, do_render=True)
    finally:
        vis.destroy_window()
    if not args.quiet:
        print(file=sys.stderr)
    if args.json:
        print_json(stats.as_json())
    return 0


def _size(spec: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in spec.lower().split("x"))
    except ValueError:
        raise InputError(f"--size must be WxH, got {spec!r}") from None
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        raise InputError("--size must be 64..8192 pixels each way")
    return w, h


def body(args: argparse.Namespace) -> int:
    width, height = _size(args.size)
    if args.max_depth is not None and args.max_depth < 0:
        raise InputError("--max-depth must be >= 0")
    if not args.headless:
        return _window(args, width, height)
    if args.screenshot:
        raise InputError("--screenshot needs the window (drop --headless)")
    player = Player(args.input, lambda frame, stride: None, loop=False, speed=args.speed,
                    max_depth=args.max_depth, threads=args.threads)
    stats = player.run()
    if args.json:
        print_json(stats.as_json())
    elif not args.quiet:
        print(f"spc-play: {stats.delivered} frames delivered at {stats.delivered_fps:.2f} "
              f"frames/s ({stats.stream_fps:g} in the stream), {stats.dropped} dropped, first "
              f"frame after {stats.first_frame_latency:.2f} s, decoded at depth "
              f"{stats.decode_depth} of {stats.grid_bits}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run("spc-play", body, parser(), argv)


if __name__ == "__main__":
    sys.exit(main())

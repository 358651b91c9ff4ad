"""spc-info: what a .spc stream holds, without decoding it."""
from __future__ import annotations

import argparse
import sys

from ..bitstream import ids
from ..sequence_decoder import SpcReader
from .common import formatter, print_json, run

DESCRIPTION = """\
Show a .spc stream's header and, per frame: index, type (key/predicted), the frame it is
predicted from (its key frame, or the frame before with --reference previous), points, bytes
per component (geometry, colour, motion: the skeleton, bone and block motion that move the
reference, other) and how the colour is coded (method, luma/chroma qp, "+ref" when coded against
the colours carried from the reference). When the encoder recorded them (its `meta` chunk,
informative only), also the preset and tool settings that wrote the stream and any rate or
quality target. Nothing is decoded, so it is fast on any size of stream.
"""

TOOL_NAMES = {ids.TOOL_COLOUR: "colour", ids.TOOL_PREDICTED_FRAMES: "predicted-frames",
              ids.TOOL_SKELETON_MOTION: "skeleton-motion",
              ids.TOOL_GEOMETRY_TOLERANCE: "geometry-tolerance",
              ids.TOOL_BLOCK_MOTION: "block-motion",
              ids.TOOL_PREVIOUS_REFERENCE: "previous-reference",
              ids.TOOL_CONTEXT_CARRY: "context-carry", ids.TOOL_MOTION_STEPS: "motion-steps",
              ids.TOOL_INTERLEAVED_REFERENCE: "interleaved-reference",
              ids.TOOL_FAST_CODING: "fast-coding"}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="spc-info", description=DESCRIPTION,
                                formatter_class=formatter)
    p.add_argument("input", metavar="IN.spc")
    p.add_argument("--json", action="store_true", help="print everything as one JSON object")
    return p


def body(a: argparse.Namespace) -> int:
    with SpcReader(a.input) as r:
        h = r.header
        frames = [r.frame_info(i) for i in range(len(r))]
        major, minor = r.version
        meta = r.metadata
    tools = [n for bit, n in TOOL_NAMES.items() if h.tools & bit]
    head = {"version": f"{major}.{minor}", "frames": h.frame_count,
            "fps": f"{h.fps_num}/{h.fps_den}", "grid_bits": h.grid_bits,
            "origin": list(h.origin), "voxel_size": h.voxel_size,
            "colour": "rgb8" if h.has_colour else "none", "tools": tools,
            "skeleton_model": "stc20" if h.skeleton_model == ids.SKELETON_STC20 else "none"}
    written = {k: meta[k] for k in ("preset", "settings", "overridden", "targets") if k in meta}
    total = sum(f["bytes"] for f in frames)
    points = sum(f["points"] for f in frames)
    gop = "".join(f["type"][0].upper() for f in frames)
    if a.json:
        print_json({**head, "written_with": written or None, "gop_structure": gop,
                    "total_frame_bytes": total, "frames_detail": frames})
        return 0
    print(f"{a.input}: .spc version {head['version']}, {h.frame_count} frames at "
          f"{h.fps_num}/{h.fps_den} fps, {h.grid_bits}-bit grid, voxel size {h.voxel_size:g}, "
          f"origin {tuple(h.origin)}, colour {head['colour']}, tools: {', '.join(tools) or '-'}")
    if written:
        print(_written_with(written))
    print(f"GOP structure: {gop}")
    print(f"{'frame':>5} {'type':>9} {'ref':>4} {'points':>9} {'bytes':>9} {'geometry':>9} "
          f"{'colour':>9} {'motion':>8} {'other':>6}  colour coding")
    for f in frames:
        print(f"{f['index']:>5} {f['type']:>9} {f['ref']:>4} {f['points']:>9,} {f['bytes']:>9,} "
              f"{f['geometry_bytes']:>9,} {f['colour_bytes']:>9,} {f['motion_bytes']:>8,} "
              f"{f['other_bytes']:>6,}  {f['colour_coding'] or '-'}")
    bpp = 8 * total / max(points, 1)
    print(f"total {total:,} bytes in frames, {points:,} points, {bpp:.4f} bits per decoded point")
    return 0


def _written_with(w: dict) -> str:
    """The encoder's record of its settings, as one line."""
    line = f"written with preset {w.get('preset', '?')}"
    if w.get("overridden"):
        line += f" (overridden: {', '.join(w['overridden'])})"
    if isinstance(w.get("settings"), dict):
        line += ": " + ", ".join(f"{k} {v}" for k, v in w["settings"].items())
    if isinstance(w.get("targets"), dict):
        line += "; targets: " + ", ".join(f"{k} {v:g}" if isinstance(v, (int, float))
                                         else f"{k} {v}" for k, v in w["targets"].items())
    return line


def main(argv: list[str] | None = None) -> int:
    return run("spc-info", body, parser(), argv)


if __name__ == "__main__":
    sys.exit(main())

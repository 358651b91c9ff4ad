"""spc-encode: PLY frames → one .spc stream."""
from __future__ import annotations

import argparse
import sys
from typing import Callable

from .. import api
from ..api import EncodeSummary
from ..bitstream.ids import FRAME_TYPE_NAMES
from ..sequence_input import resolve_input
from .common import Progress, default_threads, formatter, print_json, run

DESCRIPTION = """\
Encode a sequence of PLY point-cloud frames into a .spc stream.

INPUT is a directory of .ply files (natural sort order), a glob ('cap/*.ply', quoted), a printf
pattern ('cap/frame_%04d.ply' with --first/--count) or one .ply file.

By default integer coordinates are coded losslessly on a voxel size of 1; other input is fitted
to a 10-bit grid. Frames after a key frame are predicted from it by deforming it with the
skeleton's motion; a new key frame starts when the prediction misses too much.
"""
EPILOG = """\
examples:
  spc-encode captures/ -o seq.spc
  spc-encode 'cap/frame_%04d.ply' --first 1000 --count 30 -o seq.spc --intra-only
  spc-encode gen/ -o seq.spc --skeleton gen/skeleton.json --tolerance 2 --colour-qp 20
"""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="spc-encode", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=formatter)
    p.add_argument("input", metavar="INPUT", help="directory, glob, printf pattern or .ply file")
    p.add_argument("-o", "--output", required=True, metavar="OUT.spc", help="stream to write")
    p.add_argument("--first", type=int, help="first frame number (pattern) or position")
    p.add_argument("--count", type=int, help="number of frames")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--voxel-size", type=float, metavar="S", help="voxel edge in input units")
    g.add_argument("--bits", type=int, metavar="B", help="fit the sequence into a 2^B grid")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    c = p.add_argument_group("colour")
    c.add_argument("--colour", "--color", choices=("lossless", "lossy"), default="lossless",
                   help="colour coding mode (default lossless)")
    c.add_argument("--colour-qp", "--color-qp", type=int, metavar="Q",
                   help="colour quantisation parameter: 0 = lossless; the step doubles every 6 "
                        "(lossy default 16)")
    c.add_argument("--geometry-only", action="store_true", help="drop colour")
    m = p.add_argument_group("prediction")
    m.add_argument("--intra-only", action="store_true", help="every frame a key frame")
    m.add_argument("--skeleton", metavar="FILE", help="per-frame joints (skeleton JSON); "
                   "without it the encoder extracts skeletons itself")
    m.add_argument("--motion", choices=("skeleton", "none"), default="skeleton",
                   help="'none' predicts from the key frame as it is (for comparison)")
    m.add_argument("--tolerance", type=float, default=0, metavar="T",
                   help="lossy predicted geometry: keep predicted voxels within T voxels "
                        "(Euclidean; 1 = face neighbours, 1.8 = the whole 3x3x3) of the target "
                        "and code only what they miss; at most 8 (default 0: lossless)")
    m.add_argument("--prune", type=int, default=4, metavar="N",
                   help="with --tolerance: also drop missed specks of at most N voxels within "
                        "2T of the prediction, capture noise that costs many bits (default 4; "
                        "0 keeps every target voxel within T)")
    m.add_argument("--block-motion", choices=("on", "off"), default="on",
                   help="refine the skinned prediction by moving blocks of voxels by searched "
                        "offsets: with --tolerance it saves about a third of the bits, lossless "
                        "1-2 %%; needs a version 1.3 decoder, 'off' writes streams a 1.0 "
                        "decoder reads (default on)")
    m.add_argument("--block-size", type=int, choices=(8, 16, 32), metavar="N",
                   help="edge of the motion blocks in voxels: 8, 16 or 32 (default: 32 "
                        "lossless, 16 with --tolerance)")
    m.add_argument("--reference", choices=("key", "previous", "interleaved"), default="key",
                   help="what a predicted frame is predicted from: its GOP's key frame; the "
                        "frame before it (nearer in time, so fewer bits; lossless geometry "
                        "only; needs a version 1.4 decoder, which then decodes a GOP's frames "
                        "one after another); or 'interleaved', the frame two before it (even "
                        "and odd frames form two chains that decode two frames at once, for "
                        "3-4 %% more bits than 'previous'; needs a version 1.6 decoder) "
                        "(default key)")
    m.add_argument("--context-carry", choices=("on", "off"), default="on",
                   help="a predicted frame's geometry coder starts from what coding its "
                        "reference frame taught it, instead of from scratch: 7-10 %% fewer "
                        "geometry bits lossless; needs a version 1.5 decoder, 'off' writes "
                        "streams older decoders read (default on)")
    m.add_argument("--motion-steps", choices=("on", "off"), default="on",
                   help="send the bone motion on steps fitted to the grid (each moves a voxel "
                        "by at most about a quarter voxel) instead of at full precision: about "
                        "half "
                        "the side information; needs a version 1.6 decoder, 'off' writes "
                        "streams older decoders read (default on)")
    m.add_argument("--gop-threshold", type=float, default=0.98, metavar="R",
                   help="start a new key frame when a predicted frame's geometry and side "
                        "information would cost more than R times a key frame's (the residual "
                        "is too large; colour falls back to intra by itself); R >= 1: the "
                        "residual never forces a key frame, only --max-gop does (default 0.98)")
    m.add_argument("--max-gop", type=int, default=32, metavar="N", help="longest GOP (default 32)")
    p.add_argument("--threads", type=int, metavar="N", default=default_threads(),
                   help="search the motion of N later frames while a frame is coded; the "
                        "stream is the same for any N (default: %(default)s)")
    add_scaleout_options(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")
    return p


def body(a: argparse.Namespace) -> int:
    files = resolve_input(a.input, a.first, a.count)
    prog = Progress(a.quiet or a.json)
    encode = scaleout(a)            # api.encode, or the segmented run of the same options
    try:
        s = encode(files, a.output, voxel_size=a.voxel_size, bits=a.bits, fps=a.fps,
                   colour=a.colour, colour_qp=a.colour_qp, geometry_only=a.geometry_only,
                   intra_only=a.intra_only, motion=a.motion, skeleton=a.skeleton,
                   tolerance=a.tolerance, prune=a.prune,
                   block_motion=a.block_motion == "on", block_size=a.block_size,
                   reference=a.reference, context_carry=a.context_carry == "on",
                   motion_steps=a.motion_steps == "on",
                   gop_threshold=a.gop_threshold, max_gop=a.max_gop,
                   threads=a.threads, progress=prog)
    finally:
        prog.close()
    comp = s.component_bytes()
    if a.json:
        print_json({"output": str(s.path), "frames": len(s.reports), "bytes": s.bytes,
                    "input_points": s.input_points, "bits_per_point": s.bits_per_point,
                    "component_bytes": comp, "seconds": s.seconds,
                    "frames_per_second": len(s.reports) / s.seconds, "grid": {
                        "origin": s.grid.origin, "voxel_size": s.grid.voxel_size,
                        "bits": s.grid.bits, "reason": s.grid.reason},
                    "gop": [FRAME_TYPE_NAMES[r.frame_type][0].upper() for r in s.reports],
                    "notes": s.notes, **scaleout_fields(s)})
    elif not a.quiet:
        err = sys.stderr
        print(f"grid: {s.grid.reason} (origin {tuple(round(c, 6) for c in s.grid.origin)}, "
              f"{s.grid.bits} bits)", file=err)
        for n in s.notes:
            print(f"note: {n}", file=err)
        if "segments" in scaleout_fields(s):
            print(scaleout_line(s), file=err)
        gop = "".join(FRAME_TYPE_NAMES[r.frame_type][0].upper() for r in s.reports)
        parts = ", ".join(f"{k} {8 * v / max(s.input_points, 1):.3f}" for k, v in comp.items())
        print(f"{s.path}: {len(s.reports)} frames, {s.bytes:,} bytes, "
              f"{s.bits_per_point:.4f} bits/point ({parts}), "
              f"{len(s.reports) / s.seconds:.2f} frames/s; GOPs {gop}", file=err)
    return 0


# --- scale-out (docs/scale-out.md): segments, a Dask cluster, resuming; run by pccodec.scaleout

def add_scaleout_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "scale-out", "cut the sequence into segments at key frames, code each as one task "
                     "(on Dask workers with --workers/--scheduler, needs pccodec[distributed]) "
                     "and join them; the output is the same bytes with or without workers")
    w = g.add_mutually_exclusive_group()
    w.add_argument("--workers", type=int, metavar="N",
                   help="start a local cluster of N worker processes for the run")
    w.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="use this existing Dask cluster (its workers must see INPUT at the "
                        "same path)")
    g.add_argument("--segment", type=int, metavar="K",
                   help="frames per segment, each starting with a key frame (default: "
                        "--max-gop)")
    g.add_argument("--resume", metavar="DIR",
                   help="keep each finished segment in DIR; run again with the same DIR to "
                        "finish an interrupted run without coding those segments again")


def scaleout(a: argparse.Namespace) -> Callable[..., EncodeSummary]:
    """encode_segmented with the scale-out options, or for none of them api.encode."""
    if a.workers is None and a.scheduler is None and a.segment is None and a.resume is None:
        return api.encode
    import functools
    import logging

    from ..scaleout.run import encode_segmented
    # The run's own one-line errors say what went wrong; Dask's client would log it again.
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
    return functools.partial(encode_segmented, segment=a.segment, workers=a.workers,
                             scheduler=a.scheduler, resume=a.resume)


def scaleout_fields(s) -> dict:
    """The segmented run's figures for --json (none for a plain encode)."""
    if not hasattr(s, "segments"):
        return {}
    return {"segments": s.segments, "segments_reused": s.reused,
            "segments_restarted": s.restarted, "segment_seconds": s.segment_seconds}


def scaleout_line(s) -> str:
    return (f"segments: {s.segments}, {s.reused} taken from --resume, {s.restarted} started "
            "again after a lost worker")


def main(argv: list[str] | None = None) -> int:
    return run("spc-encode", body, parser(), argv)


if __name__ == "__main__":
    sys.exit(main())

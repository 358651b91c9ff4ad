"""spc-encode: PLY frames → one .spc stream."""
from __future__ import annotations

import argparse
import sys
from typing import Callable

from .. import api
from ..api import EncodeSummary
from ..bitstream.ids import FRAME_TYPE_NAMES
from ..presets import DEFAULT_PRESET, PRESET_HELP, PRESETS
from ..sequence_input import resolve_input
from .common import Progress, default_threads, formatter, print_json, run

DESCRIPTION = """\
Encode a sequence of PLY point-cloud frames into a .spc stream.

INPUT is a directory of .ply files (natural sort order), a glob ('cap/*.ply', quoted), a printf
pattern ('cap/frame_%04d.ply' with --first/--count) or one .ply file.

Say what you want with --preset (which coding tools, default balanced: the fewest bits for
lossless geometry) and, for a lossy stream, a target (--target-bitrate, --target-d1,
--target-y: the encoder then chooses voxel size, tolerance and colour qp itself). The options
under "coding tools" override the preset one by one; docs/encoder-presets.md gives each
preset's settings and what they cost and save.

By default integer coordinates are coded losslessly on a voxel size of 1; other input is fitted
to a 10-bit grid. Frames after a key frame are predicted from earlier frames by deforming them
with the skeleton's motion; a new key frame starts when the prediction misses too much.
"""
EPILOG = """\
examples:
  spc-encode captures/ -o seq.spc
  spc-encode captures/ -o seq.spc --preset fast-decode
  spc-encode captures/ -o seq.spc --target-bitrate 20
  spc-encode captures/ -o seq.spc --geometry-only --target-d1 68
  spc-encode 'cap/frame_%04d.ply' --first 1000 --count 30 -o seq.spc --intra-only
  spc-encode gen/ -o seq.spc --skeleton gen/skeleton.json --tolerance 2 --colour-qp 20
"""


def _on_off(v: str) -> bool:
    return v == "on"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="spc-encode", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=formatter)
    p.add_argument("input", metavar="INPUT", help="directory, glob, printf pattern or .ply file")
    p.add_argument("-o", "--output", required=True, metavar="OUT.spc", help="stream to write")
    p.add_argument("--first", type=int, help="first frame number (pattern) or position")
    p.add_argument("--count", type=int, help="number of frames")
    p.add_argument("--preset", choices=tuple(PRESETS), default=DEFAULT_PRESET,
                   help="the coding-tool settings: "
                        + "; ".join(f"{k}: {v}" for k, v in PRESET_HELP.items()).replace("%", "%%")
                        + " (default %(default)s)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--voxel-size", type=float, metavar="S", help="voxel edge in input units")
    g.add_argument("--bits", type=int, metavar="B", help="fit the sequence into a 2^B grid")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    t = p.add_argument_group("targets (the encoder chooses voxel size, tolerance and colour qp)")
    t.add_argument("--target-bitrate", type=float, metavar="MBIT_PER_S",
                   help="land the whole stream on this many Mbit/s at --fps: the colour qp "
                        "moves, or without lossy colour the voxel size and tolerance")
    t.add_argument("--target-d1", type=float, metavar="DB",
                   help="geometry quality (D1 PSNR of the sequence, docs/metrics.md): the voxel "
                        "size and tolerance move")
    t.add_argument("--target-y", type=float, metavar="DB",
                   help="colour quality (luma PSNR of the sequence on the coded points): the "
                        "colour qp moves")
    t.add_argument("--peak", type=float, metavar="P",
                   help="the D1 PSNR's peak (default 1023, a 10-bit grid)")
    c = p.add_argument_group("colour")
    c.add_argument("--colour", "--color", choices=("lossless", "lossy"),
                   help="colour coding mode (default lossless, unless --colour-qp or a target "
                        "asks for lossy)")
    c.add_argument("--colour-qp", "--color-qp", type=int, metavar="Q",
                   help="lossy colour quantisation parameter 1..63: the step doubles every 6 "
                        "(default 16 with --colour lossy)")
    c.add_argument("--geometry-only", action="store_true", help="drop colour")
    m = p.add_argument_group("prediction")
    m.add_argument("--intra-only", action="store_true", help="every frame a key frame")
    m.add_argument("--skeleton", metavar="FILE", help="per-frame joints (skeleton JSON); "
                   "without it the encoder extracts skeletons itself")
    m.add_argument("--tolerance", type=float, metavar="T",
                   help="lossy predicted geometry: keep predicted voxels within T voxels "
                        "(Euclidean; 1 = face neighbours, 1.8 = the whole 3x3x3) of the target "
                        "and code only what they miss; at most 8 (default 0: lossless)")
    k = p.add_argument_group("coding tools (each overrides --preset; defaults: the preset's)")
    k.add_argument("--motion", choices=("skeleton", "none"),
                   help="'none' predicts from the reference as it is (for comparison)")
    k.add_argument("--prune", type=int, metavar="N",
                   help="with --tolerance: also drop missed specks of at most N voxels within "
                        "2T of the prediction (0 keeps every target voxel within T)")
    k.add_argument("--block-motion", choices=("on", "off"),
                   help="refine the skinned prediction by moving blocks of voxels by searched "
                        "offsets (bitstream 1.3; 'off' writes streams a 1.0 decoder reads)")
    k.add_argument("--block-size", type=int, choices=(8, 16, 32), metavar="N",
                   help="edge of the motion blocks in voxels: 8, 16 or 32 (unset: 32 lossless, "
                        "16 with a tolerance)")
    k.add_argument("--reference", choices=("key", "previous", "interleaved"),
                   help="what a predicted frame is predicted from: its GOP's key frame (frames "
                        "decode in parallel); the frame before (bitstream 1.4, lossless "
                        "geometry only; a GOP decodes one frame after another); or the frame "
                        "two before (bitstream 1.6, lossless only: two chains that decode two "
                        "frames at once)")
    k.add_argument("--context-carry", choices=("on", "off"),
                   help="a predicted frame's geometry coder starts from what coding its "
                        "reference taught it (bitstream 1.5; 'off' for older decoders)")
    k.add_argument("--motion-steps", choices=("on", "off"),
                   help="send the bone motion on steps fitted to the grid instead of at full "
                        "precision (bitstream 1.6; 'off' for older decoders)")
    k.add_argument("--colour-inter", choices=("on", "off"),
                   help="lossy colour of predicted frames may be predicted from the transformed "
                        "prediction's colours (inter RAHT, bitstream 1.7; 'off' for older "
                        "decoders)")
    k.add_argument("--profile", choices=("default", "fast"),
                   help="'fast': the fast-decoding profile (bitstream 1.8, docs/fast-profile.md): "
                        "geometry and colour coders chosen for decoding speed, more bytes; "
                        "'default' compresses best")
    k.add_argument("--gop-threshold", type=float, metavar="R",
                   help="start a new key frame when a predicted frame's geometry and side "
                        "information would cost more than R times a key frame's; R >= 1: only "
                        "--max-gop starts one")
    k.add_argument("--max-gop", type=int, metavar="N", help="longest GOP in frames")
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
    flag = {k: None if getattr(a, k) is None else _on_off(getattr(a, k))
            for k in ("block_motion", "context_carry", "motion_steps", "colour_inter")}
    encode = scaleout(a)            # api.encode, or the segmented run of the same options
    try:
        s = encode(files, a.output, preset=a.preset, voxel_size=a.voxel_size, bits=a.bits,
                   fps=a.fps, colour=a.colour, colour_qp=a.colour_qp,
                   geometry_only=a.geometry_only, intra_only=a.intra_only, skeleton=a.skeleton,
                   tolerance=a.tolerance, target_bitrate=a.target_bitrate,
                   target_d1=a.target_d1, target_y=a.target_y, peak=a.peak,
                   threads=a.threads, progress=prog, motion=a.motion, prune=a.prune,
                   block_size=a.block_size, reference=a.reference, profile=a.profile,
                   gop_threshold=a.gop_threshold, max_gop=a.max_gop, **flag)
    finally:
        prog.close()
    comp = s.component_bytes()
    for w in s.warnings:        # even with --json or --quiet: a missed target is not silent
        print(f"spc-encode: warning: {w}", file=sys.stderr)
    if a.json:
        print_json({"output": str(s.path), "frames": len(s.reports), "bytes": s.bytes,
                    "input_points": s.input_points, "bits_per_point": s.bits_per_point,
                    "component_bytes": comp, "seconds": s.seconds,
                    "frames_per_second": len(s.reports) / s.seconds, "grid": {
                        "origin": s.grid.origin, "voxel_size": s.grid.voxel_size,
                        "bits": s.grid.bits, "reason": s.grid.reason},
                    "gop": [FRAME_TYPE_NAMES[r.frame_type][0].upper() for r in s.reports],
                    "settings": s.settings, "rate_control": s.rate_control,
                    "notes": s.notes, "warnings": s.warnings, **scaleout_fields(s)})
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
        print(f"preset {s.settings['preset']}"
              + (f" (overridden: {', '.join(s.settings['overridden'])})"
                 if s.settings["overridden"] else ""), file=err)
        if s.rate_control is not None:
            print(f"rate control: {_landing(s.rate_control)}", file=err)
        print(f"{s.path}: {len(s.reports)} frames, {s.bytes:,} bytes, "
              f"{s.bits_per_point:.4f} bits/point ({parts}), "
              f"{len(s.reports) / s.seconds:.2f} frames/s; GOPs {gop}", file=err)
    return 0


def _landing(rc: dict) -> str:
    r = rc["landed"]
    out = [f"{r['mbit_per_s']:.2f} Mbit/s"]
    if "bitrate_off" in r:
        out[0] += f" ({100 * r['bitrate_off']:+.1f} % from the target)"
    for q in ("d1", "y"):
        if f"{q}_db" in r:
            out.append(f"{q.upper()} {r[f'{q}_db']:.2f} dB ({r[f'{q}_off_db']:+.2f})")
    if rc["voxel_size"] is not None:
        out.append(f"voxel size {rc['voxel_size']:.4g}")
    return ", ".join(out)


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

#!/usr/bin/env python3
"""Predicted-frame benchmark: intra-only against predicted frames (lossless, --motion none,
skeleton-driven, and at several tolerances), on loot frames and/or generated sequences, in one
table: bits per input point by component (geometry, colour, motion side information), D1 PSNR,
the residual |target XOR prediction| with and without skeletal deformation, GOP structure, and
encode/decode frames/s (decode also with --threads frame threads: a GOP's predicted frames
decode at once once its key frame is decoded) and the process's peak resident memory while
encoding and while decoding with frame threads (it also holds the input clouds). On loot the
table ends with the anchors' lossless rows (../shared/anchors): TMC13 v23 intra on the same
frames, TMC13's inter coding and PCL's octree I- and XOR P-frames on loot 1-30.

--previous adds lossless rows whose frames are each predicted from the frame before
(--reference previous, bitstream 1.4), with and without context carry (bitstream 1.5), with
full-precision bone motion (no motion steps, bitstream 1.6) and with 16³ blocks (the
tolerance's size, which leave a smaller residual than lossless 32³ ones), and rows predicted
from the frame two before (--reference interleaved, bitstream 1.6: two chains that decode at
once); their residual is compared with that of their reference used as it is.

Loot frames get skeletons from the encoder's own extractor; generated sequences
(tools/make_sequence.py) use their ground-truth skeleton.json unless --extract is given."""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchlib import anchors, dump_json, parse_frames, peak_rss, print_table

import pccodec
from pccodec.datasets import loot_frame
from pccodec.metrics import compute_metrics
from pccodec.ply import read_ply


def configs(tolerances: list[float], previous: bool) -> list[tuple[str, dict]]:
    # Without deformation and without blocks: the residual the skeleton is measured against.
    plain = {"motion": "none", "block_motion": False}
    key = {"reference": "key"}          # the "predicted" rows: from the GOP's key frame
    out = [("intra-only", {"intra_only": True}),
           ("predicted, motion none", {**plain, **key, "gop_threshold": 1}),
           ("predicted, skeleton, no context carry", {**key, "gop_threshold": 1,
                                                      "context_carry": False}),
           ("predicted, skeleton", {**key, "gop_threshold": 1}),
           ("predicted, skeleton, auto GOP", key)]
    if previous:
        prev = {"gop_threshold": 1, "reference": "previous"}
        out += [(f"{PREVIOUS}, motion none", {**plain, **prev}),
                (f"{PREVIOUS}, skeleton, no context carry", {"context_carry": False, **prev}),
                (f"{PREVIOUS}, skeleton, full-precision motion", {"motion_steps": False,
                                                                   **prev}),
                (f"{PREVIOUS}, skeleton", prev),
                (f"{PREVIOUS}, skeleton, 16³ blocks", {"block_size": 16, **prev})]
        inter = {"gop_threshold": 1, "reference": "interleaved"}
        out += [(f"{INTERLEAVED}, motion none", {**plain, **inter}),
                (f"{INTERLEAVED}, skeleton", inter)]
    out += [(f"predicted, tolerance {t:g}", {"tolerance": t, "gop_threshold": 1})
            for t in tolerances]
    return out


PREVIOUS = "from the frame before"     # the rows of --reference previous
INTERLEAVED = "interleaved"            # the rows of --reference interleaved (two back)


def run(name: str, files: list[Path], clouds, skeleton, opts: dict, colour: bool, peak: float,
        tmp: Path, metrics: bool, quiet: bool, threads: int) -> dict:
    path = tmp / "b.spc"
    o = dict(opts)
    if skeleton is not None and o.get("motion") != "none":
        o["skeleton"] = skeleton
    with peak_rss() as enc_mem:
        s = pccodec.encode(files, path, geometry_only=not colour, max_gop=len(files),
                           threads=threads, **o)
    t0 = time.perf_counter()
    with pccodec.open(path) as r:
        dec = list(r)
    dt = time.perf_counter() - t0
    n = s.input_points
    comp = s.component_bytes()
    row = {"config": name, "frames": len(files), "bpp": 8 * s.bytes / n,
           "geom_bpp": 8 * comp.get("geometry", 0) / n,
           "colour_bpp": 8 * comp.get("colour", 0) / n if colour else None,
           "motion_bpp": 8 * comp.get("motion", 0) / n,
           "gop": "".join("K" if r.frame_type == 0 else "p" for r in s.reports),
           "residual": sum(r.residual_voxels or 0 for r in s.reports if r.frame_type == 1),
           "enc_fps": len(files) / s.seconds, "dec_fps": len(files) / dt,
           "enc_peak_mib": enc_mem["peak"] / 2**20}
    if threads > 1:
        t0 = time.perf_counter()
        with peak_rss() as dec_mem, pccodec.open(path, threads=threads) as r:
            same = all(np.array_equal(f.voxels, g.voxels) for f, g in zip(r, dec))
        row["dec_fps_thr"] = len(files) / (time.perf_counter() - t0)
        row["dec_peak_mib"] = dec_mem["peak"] / 2**20
        if not same:
            raise SystemExit(f"bench_inter: {name}: frame threads changed the output")
    if metrics and opts.get("tolerance"):
        d1 = [compute_metrics(c.positions, f.positions, peak=peak, point_to_plane=False).d1_psnr
              for c, f in zip(clouds, dec)]
        mse = np.mean([10.0 ** (-v / 10.0) for v in d1])      # sequence PSNR: of the mean MSE
        row["d1_psnr"] = float("inf") if mse == 0 else float(-10.0 * np.log10(mse))
    elif metrics:
        exact = all(len(f) == len(np.unique(c.positions, axis=0)) for c, f in zip(clouds, dec))
        row["d1_psnr"] = float("inf") if exact else None
    if not quiet:
        print(f"  {name}: {row['bpp']:.4f} bpp, GOPs {row['gop']}", file=sys.stderr)
    return row


def anchor_rows(frames: list[int]) -> list[dict]:
    """The anchors' lossless geometry rows: TMC13 intra summed over these frames, and the
    30-frame sequence rows (TMC13 inter, PCL)."""
    want = {f"loot_{i:04d}" for i in frames}
    intra = [a for a in anchors() if a["frame"] in want and a["codec"].startswith("tmc13")
             and a["setting"] == "lossless geometry"]
    rows = []
    if len(intra) == len(want):
        pts = sum(int(a["points"]) for a in intra)
        rows.append({"config": "tmc13-v23 intra (anchor)", "frames": len(intra),
                     "bpp": 8 * sum(int(a["bytes"]) for a in intra) / pts,
                     "enc_fps": len(intra) / sum(float(a["enc_s"]) for a in intra),
                     "dec_fps": len(intra) / sum(float(a["dec_s"]) for a in intra),
                     "gop": "K" * len(intra)})
    for a in anchors():
        if a["frame"] == "loot_0001..0030" and a["setting"].startswith("lossless geometry") \
                and "colour" not in a["setting"]:
            setting = a["setting"].removeprefix("lossless geometry, ").removesuffix(", 30 frames")
            rows.append({"config": f"{a['codec'].split('-octree')[0]} {setting} "
                                   "(anchor, loot 1-30)", "frames": 30, "bpp": float(a["bpp"])})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--loot", metavar="A:B", help="loot frames A..B-1 (1-based), e.g. 1:31")
    ap.add_argument("--sequence", metavar="DIR", action="append", default=[],
                    help="a generated sequence folder (frames + skeleton.json); repeatable")
    ap.add_argument("--extract", action="store_true",
                    help="extract skeletons even where a skeleton.json exists")
    ap.add_argument("--tolerances", default="1,2,4", help="tolerances to run (default 1,2,4)")
    ap.add_argument("--colour", action="store_true", help="code colour too (default geometry)")
    ap.add_argument("--previous", action="store_true",
                    help="also code lossless rows with each frame predicted from the frame "
                         "before (--reference previous: without context carry, with full-"
                         "precision motion, as it is, with 16³ blocks) and from the frame two "
                         "before (--reference interleaved); their residual is compared with "
                         "their reference as it is")
    ap.add_argument("--no-metrics", action="store_true", help="skip D1 PSNR")
    ap.add_argument("--threads", type=int, default=2,
                    help="encode with this many motion threads, and also decode with this many "
                         "frame threads (default 2; 1 = single-threaded)")
    ap.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    ap.add_argument("-q", "--quiet", action="store_true", help="only the final table")
    a = ap.parse_args(argv)
    sources = []
    if a.loot:
        paths = [loot_frame(i) for i in parse_frames(a.loot)]
        if any(p is None for p in paths):
            print("bench_inter: error: loot frames not available", file=sys.stderr)
            return 1
        sources.append((f"loot {a.loot}", paths, None, 1023.0))
        loot_anchors = anchor_rows(parse_frames(a.loot))
    for d in a.sequence:
        d = Path(d)
        files = sorted(d.glob("frame_*.ply"))
        skel = d / "skeleton.json"
        bits = int(np.ceil(np.log2(max(read_ply(files[0]).positions.max(), 1) + 1)))
        sources.append((d.name, files, None if a.extract or not skel.exists() else skel,
                        float((1 << bits) - 1)))
    if not sources:
        ap.error("give --loot and/or --sequence")
    tols = [float(t) for t in a.tolerances.split(",") if t]
    rows = []
    with tempfile.TemporaryDirectory() as td:
        for label, files, skel, peak in sources:
            clouds = [read_ply(f) for f in files]
            if not a.quiet:
                print(f"{label}: {len(files)} frames", file=sys.stderr)
            for name, opts in configs(tols, a.previous):
                row = run(name, files, clouds, skel, opts, a.colour, peak, Path(td),
                          not a.no_metrics, a.quiet, a.threads)
                row["source"] = label
                rows.append(row)
    for label in dict.fromkeys(r["source"] for r in rows):
        rs = [r for r in rows if r["source"] == label]
        intra = rs[0]["bpp"]
        none = {ref: next((r["residual"] for r in rs if r["config"] == f"{ref}, motion none"), 0)
                for ref in ("predicted", PREVIOUS, INTERLEAVED)}
        for r in rs:
            r["vs_intra"] = r["bpp"] / intra
            base = none[next((ref for ref in (PREVIOUS, INTERLEAVED)
                              if r["config"].startswith(ref)), "predicted")]
            r["residual_vs_none"] = r["residual"] / base if base and r["residual"] else None
        if label.startswith("loot"):
            rs = rs + loot_anchors
        print(f"\n{label}")
        print_table(rs, [("config", "config", ""), ("bpp", "bpp", ".4f"),
                         ("vs_intra", "× intra", ".3f"), ("geom_bpp", "geom", ".4f"),
                         ("colour_bpp", "colour", ".4f"), ("motion_bpp", "motion", ".4f"),
                         ("d1_psnr", "D1 dB", ".2f"), ("residual", "residual vox", ",d"),
                         ("residual_vs_none", "÷ none", ".3f"), ("enc_fps", "enc f/s", ".2f"),
                         ("dec_fps", "dec f/s", ".2f"),
                         ("dec_fps_thr", f"dec f/s {a.threads} thr", ".2f"),
                         ("enc_peak_mib", "enc peak MiB", ".0f"),
                         ("dec_peak_mib", "dec peak MiB", ".0f"), ("gop", "GOPs", "")])
    dump_json(rows, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

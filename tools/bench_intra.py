#!/usr/bin/env python3
"""Intra (key-frame) benchmark on the real loot frames: pccodec geometry-only and with colour,
DracoPy on the same grid, and the TMC13 anchors, in one table: bits per point (by component),
encode/decode frames/s after warm-up (median of --repeat runs per frame), peak memory while
decoding, and the throughput of decoding the frames as one sequence with frame threads.

Every frame is coded as a key frame (`--intra-only`). Needs ../shared (the loot frames)."""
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


def sequence_decode(path: Path, threads: int, repeat: int) -> tuple[float, float]:
    """(frames/s, peak MiB) of iterating a whole stream with `threads` frame threads, the
    median of `repeat` passes: a player's throughput rather than one frame's latency."""
    times, mem = [], None
    for _ in range(repeat):
        with peak_rss() as m:
            t0 = time.perf_counter()
            with pccodec.open(path, threads=threads) as r:
                n = sum(1 for _ in r)
            times.append(time.perf_counter() - t0)
        mem = mem or m
    return n / float(np.median(times)), mem["peak"] / 2**20


def bench_pccodec(clouds, geometry_only: bool, colour_qp: int, tmp: Path,
                  repeat: int, threads: int) -> list[dict]:
    rows = []
    # Warm-up: compile or load every kernel once on a small frame.
    small = (clouds[0].positions[:5000], clouds[0].colours[:5000])
    opts = dict(intra_only=True, geometry_only=geometry_only,
                colour="lossy" if colour_qp else "lossless", colour_qp=colour_qp or None)
    pccodec.encode([small], tmp / "warm.spc", **opts)
    list(pccodec.open(tmp / "warm.spc"))
    for k, c in enumerate(clouds):
        path = tmp / f"f{k}.spc"
        encs, decs = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            s = pccodec.encode([c], path, **opts)
            encs.append(time.perf_counter() - t0)
        for rep in range(repeat):
            with peak_rss() as m:
                t0 = time.perf_counter()
                with pccodec.open(path) as r:
                    f = r[0]
                decs.append(time.perf_counter() - t0)
            if rep == 0:
                mem = m
        enc, dec = float(np.median(encs)), float(np.median(decs))
        ok = len(f) == len(c)
        if ok and not colour_qp:
            a = np.lexsort(np.asarray(f.positions).T)
            b = np.lexsort(c.positions.T)
            ok = np.array_equal(f.positions[a], c.positions[b]) and (
                geometry_only or np.array_equal(f.colours[a], c.colours[b]))
        comp = s.component_bytes()
        n = len(c)
        yuv = {}
        if colour_qp:
            m = compute_metrics(c.positions, f.positions, colours_a=c.colours,
                                colours_b=f.colours, point_to_plane=False)
            yuv = {f"{ch}_psnr": m.colour_psnr(ch) for ch in "yuv"}
        rows.append({**yuv, "codec": "pccodec", "setting": ("geometry" if geometry_only else
                     "geometry+colour" + (f" qp {colour_qp}" if colour_qp else "")),
                     "points": n, "bytes": s.bytes, "bpp": 8 * s.bytes / n,
                     "geom_bpp": 8 * comp.get("geometry", 0) / n,
                     "colour_bpp": 8 * comp.get("colour", 0) / n,
                     "enc_fps": 1 / enc, "dec_fps": 1 / dec, "dec_peak_mib": mem["peak"] / 2**20,
                     "dec_delta_mib": mem["delta"] / 2**20,
                     "exact": ok if not colour_qp else None})
    if threads > 1:
        seq = tmp / "seq.spc"
        pccodec.encode(list(clouds), seq, **opts)
        fps, peak = sequence_decode(seq, threads, repeat)
        for r in rows:
            r["seq_dec_fps"], r["seq_dec_peak_mib"] = fps, peak
    return rows


def bench_draco(clouds, with_colour: bool) -> list[dict]:
    import DracoPy
    rows = []
    for c in clouds:
        lo = c.positions.min(axis=0)
        span = float((c.positions.max(axis=0) - lo).max())
        bits = max(int(np.ceil(np.log2(span + 1))), 1)
        kw = dict(quantization_bits=bits, compression_level=10,
                  quantization_range=float((1 << bits) - 1), quantization_origin=lo.tolist())
        if with_colour:
            kw["colors"] = c.colours
        t0 = time.perf_counter()
        buf = DracoPy.encode(c.positions.astype(np.float32), **kw)
        enc = time.perf_counter() - t0
        t0 = time.perf_counter()
        DracoPy.decode(buf)
        dec = time.perf_counter() - t0
        rows.append({"codec": "draco (DracoPy)", "setting": ("geometry+colour" if with_colour
                     else "geometry") + f", {bits}-bit grid, cl 10", "points": len(c),
                     "bytes": len(buf), "bpp": 8 * len(buf) / len(c), "enc_fps": 1 / enc,
                     "dec_fps": 1 / dec})
    return rows


def anchor_rows(frames: list[int], lossy_colour: bool) -> list[dict]:
    """TMC13's lossless rows for these frames, and (with lossy colour) its CTC rate points,
    whose colour bytes at a Y-PSNR are what our lossy colour is compared with."""
    want = {f"loot_{i:04d}" for i in frames}
    rows = []
    for a in anchors():
        if lossy_colour and a["frame"] in want and "RAHT colour qp" in a["setting"]:
            n = int(a["points"])
            rows.append({"codec": a["codec"] + " (anchor)", "setting": a["setting"][:3] +
                         " colour (geometry lossy)", "points": n, "bytes": int(a["bytes"]),
                         "bpp": float(a["bpp"]), "colour_bpp": 8 * int(a["colour_bytes"]) / n,
                         "y_psnr": float(a["y_psnr"])})
        if a["frame"] in want and a["codec"].startswith("tmc13") \
                and a["setting"].startswith("lossless") and "inter" not in a["setting"]:
            n = int(a["points"])
            rows.append({"codec": a["codec"] + " (anchor)", "setting": a["setting"], "points": n,
                         "bytes": int(a["bytes"]), "bpp": float(a["bpp"]),
                         "geom_bpp": 8 * int(a["geometry_bytes"]) / n,
                         "colour_bpp": 8 * int(a["colour_bytes"]) / n if a["colour_bytes"] else None,
                         "enc_fps": 1 / float(a["enc_s"]) if a["enc_s"] else None,
                         "dec_fps": 1 / float(a["dec_s"]) if a["dec_s"] else None})
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    """One row per (codec, setting): totals and means over the frames."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["codec"], r["setting"]), []).append(r)
    out = []
    for (codec, setting), rs in groups.items():
        pts = sum(r["points"] for r in rs)
        row = {"codec": codec, "setting": setting, "frames": len(rs),
               "bpp": 8 * sum(r["bytes"] for r in rs) / pts}
        for k in ("geom_bpp", "colour_bpp"):
            if all(r.get(k) is not None for r in rs):
                row[k] = sum(r[k] * r["points"] for r in rs) / pts
        for k in ("enc_fps", "dec_fps"):
            if all(r.get(k) for r in rs):
                row[k] = len(rs) / sum(1 / r[k] for r in rs)
        for k in ("dec_peak_mib", "seq_dec_peak_mib", "seq_dec_fps"):
            if all(k in r for r in rs):
                row[k] = max(r[k] for r in rs)
        for k in ("y_psnr", "u_psnr", "v_psnr"):
            if all(r.get(k) is not None for r in rs):
                row[k] = float(np.mean([r[k] for r in rs]))
        if all(r.get("exact") is not None for r in rs):
            row["exact"] = "yes" if all(r["exact"] for r in rs) else "NO"
        out.append(row)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", default="1:4", help="loot frames, e.g. 1:4 (1..3) or 1,5,9")
    ap.add_argument("--colour-qp", type=int, nargs="*", default=[],
                    help="also measure lossy colour at these qps")
    ap.add_argument("--repeat", type=int, default=3,
                    help="time each encode and decode this many times and report the median "
                         "(default 3: a shared machine's load comes and goes)")
    ap.add_argument("--threads", type=int, default=2,
                    help="also decode the frames as one intra-only sequence with this many frame "
                         "threads and report its frames/s (default 2; 1 = skip)")
    ap.add_argument("--no-draco", action="store_true", help="skip DracoPy")
    ap.add_argument("--json", metavar="FILE", help="write all rows as JSON")
    ap.add_argument("-q", "--quiet", action="store_true", help="no per-frame table")
    a = ap.parse_args(argv)
    frames = parse_frames(a.frames)
    paths = [loot_frame(i) for i in frames]
    if any(p is None for p in paths):
        print("bench_intra: error: the loot frames (../shared/data/loot) are not available",
              file=sys.stderr)
        return 1
    clouds = [read_ply(p) for p in paths]
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        rows += bench_pccodec(clouds, True, 0, tmp, a.repeat, a.threads)
        rows += bench_pccodec(clouds, False, 0, tmp, a.repeat, a.threads)
        for qp in a.colour_qp:
            rows += bench_pccodec(clouds, False, qp, tmp, a.repeat, a.threads)
    if not a.no_draco:
        rows += bench_draco(clouds, False) + bench_draco(clouds, True)
    rows += anchor_rows(frames, bool(a.colour_qp))
    summary = summarise(rows)
    if not a.quiet:
        print("per frame:")
        print_table([r for r in rows if r["codec"] == "pccodec"],
                    [("setting", "setting", ""), ("points", "points", ",d"), ("bpp", "bpp", ".4f"),
                     ("enc_fps", "enc f/s", ".2f"), ("dec_fps", "dec f/s", ".2f"),
                     ("dec_peak_mib", "dec peak MiB", ".0f")])
        print()
    print(f"loot frames {frames[0]}..{frames[-1]} ({len(frames)} frames, "
          f"{np.mean([len(c) for c in clouds]):,.0f} points each), all frames intra")
    print_table(summary, [("codec", "codec", ""), ("setting", "setting", ""),
                          ("bpp", "bpp", ".4f"), ("geom_bpp", "geom bpp", ".4f"),
                          ("colour_bpp", "colour bpp", ".4f"), ("y_psnr", "Y dB", ".2f"),
                          ("u_psnr", "U dB", ".2f"), ("v_psnr", "V dB", ".2f"),
                          ("enc_fps", "enc f/s", ".2f"),
                          ("dec_fps", "dec f/s", ".2f"), ("dec_peak_mib", "dec peak MiB", ".0f"),
                          ("seq_dec_fps", f"dec f/s {a.threads} thr", ".2f"),
                          ("seq_dec_peak_mib", "peak MiB", ".0f"), ("exact", "lossless", "")])
    if a.threads > 1:
        print(f"dec f/s: one frame at a time (latency); 'dec f/s {a.threads} thr': the frames "
              f"as one sequence, {a.threads} frames decoding at once (throughput)")
    dump_json({"frames": frames, "rows": rows, "summary": summary}, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

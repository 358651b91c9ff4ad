#!/usr/bin/env python3
"""How close the rate control lands on its targets, and what it costs against fixed settings.

For each --target, one encode with that target (pccodec.encode), the stream's real rate (file
size, at the stream's fps) and its quality measured from the decoded frames against the input
(D1 PSNR of the mean per-frame MSE, Y PSNR likewise; docs/metrics.md). With --anchors, two
encodes at fixed settings that bracket what the controller chose (the same voxel size; the
fixed tolerances or colour qps just below and above its mean), and the cost of the target
encode at its quality against the line through them in (quality, log rate): BD-rate style,
at the same final rate. Prints a table; --json writes every figure.

examples:
  tools/bench_rate_control.py --loot 1:11 --skeleton s.json --target bitrate=5,geometry_only
  tools/bench_rate_control.py --loot 1:31 --skeleton s.json --anchors --split 15 \\
      --target bitrate=5,geometry_only --target d1=68,geometry_only --target bitrate=30 \\
      --target y=40 --json rc.json
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

from benchlib import parse_frames  # (importing benchlib puts the repository on sys.path)

import numpy as np

import pccodec
from pccodec.datasets import loot_frame
from pccodec.errors import PccodecError
from pccodec.metrics.distortion import compute_metrics
from pccodec.ply import read_ply


def parse_target(spec: str) -> dict:
    """'bitrate=5,geometry_only' → {'target_bitrate': 5.0, 'geometry_only': True}."""
    out: dict = {}
    for part in spec.split(","):
        k, _, v = part.partition("=")
        if k in ("bitrate", "d1", "y"):
            out[f"target_{k}"] = float(v)
        elif k == "geometry_only":
            out["geometry_only"] = True
        elif k in ("voxel_size", "tolerance"):
            out[k] = float(v)
        else:
            raise SystemExit(f"bench_rate_control: unknown target part {part!r}")
    return out


def quality(path: Path, clouds, peak: float, colour: bool) -> dict:
    """Sequence D1 and Y PSNR (of the mean per-frame MSE) of a stream against its input, and
    the per-frame MSEs (for --split)."""
    d1, y = [], []
    with pccodec.open(path) as r:
        for f, c in zip(r, clouds):
            m = compute_metrics(c.positions, f.positions, colours_a=c.colours if colour else None,
                                colours_b=f.colours if colour else None, point_to_plane=False,
                                peak=peak)
            d1.append(m.d1_mse)
            if colour:
                y.append(max(m.a_to_b.y_mse, m.b_to_a.y_mse))
    out = {"d1_db": _psnr(np.mean(d1), 3 * peak * peak), "frame_d1_mse": d1}
    if colour:
        out["y_db"] = _psnr(np.mean(y), 255.0 ** 2)
        out["frame_y_mse"] = y
    return out


def part(row: dict, lo: int, hi: int, fps: float, peak: float) -> dict:
    """The figures of frames lo..hi-1 of a stream: rate from their own bytes (no headers),
    quality from their MSEs."""
    out = {"mbit_per_s": sum(row["frame_bytes"][lo:hi]) * 8 * fps / (hi - lo) / 1e6,
           "d1_db": _psnr(np.mean(row["frame_d1_mse"][lo:hi]), 3 * peak * peak)}
    if "frame_y_mse" in row:
        out["y_db"] = _psnr(np.mean(row["frame_y_mse"][lo:hi]), 255.0 ** 2)
    return out


def _psnr(mse: float, peak2: float) -> float:
    return math.inf if mse <= 0 else 10 * math.log10(peak2 / mse)


def run(files, clouds, path: Path, fps: float, peak: float, kw: dict) -> dict:
    t0 = time.process_time()
    s = pccodec.encode(files, path, fps=fps, peak=peak if "target_d1" in kw else None, **kw)
    cpu = time.process_time() - t0
    colour = not kw.get("geometry_only")
    row = {"bytes": s.bytes, "mbit_per_s": s.bytes * 8 * fps / len(files) / 1e6,
           "cpu_s": cpu, "rate_control": s.rate_control, "notes": s.notes,
           "warnings": s.warnings, "frame_bytes": [r.total_bytes for r in s.reports],
           **quality(path, clouds, peak, colour)}
    return row


def anchors_for(rc: dict) -> list[dict]:
    """Two fixed settings bracketing the controller's mean choice, on its grid."""
    base = {"voxel_size": rc["voxel_size"]} if rc["voxel_size"] is not None else {}
    if rc["colour_by"] is not None:
        q = float(np.mean(rc["colour_qps"]))
        lo, hi = math.floor(q), math.ceil(q)
        hi = hi if hi > lo else lo + 1
        return [{**base, "colour": "lossy", "colour_qp": lo}, {**base, "colour": "lossy",
                                                               "colour_qp": hi}]
    tols = sorted(set(rc["tolerances"][1:]))
    t = float(np.mean(rc["tolerances"][1:]))
    lo = max([x for x in tols if x <= t] or [tols[0]])
    hi = min([x for x in tols if x >= t] or [tols[-1]])
    if hi == lo:
        from pccodec.rate_control import TOLERANCES
        hi = min([x for x in TOLERANCES if x > lo] or [lo])
    return [{**base, "tolerance": lo}, {**base, "tolerance": hi}]


def cost(row: dict, anchors: list[dict], key: str) -> float | None:
    """Rate of `row` over the anchors' rate at the same quality, minus 1 (log-linear)."""
    (qa, ra), (qb, rb) = [(a[key], a["mbit_per_s"]) for a in anchors]
    if not (math.isfinite(qa) and math.isfinite(qb)) or qa == qb:
        return None
    lr = math.log(ra) + (row[key] - qa) * (math.log(rb) - math.log(ra)) / (qb - qa)
    return row["mbit_per_s"] / math.exp(lr) - 1


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--loot", metavar="A:B", help="loot frame numbers (1-based, end excluded)")
    src.add_argument("--sequence", metavar="DIR", help="a folder of PLY frames (e.g. "
                     "tools/make_sequence.py output, with its skeleton.json)")
    p.add_argument("--skeleton", metavar="FILE", help="skeleton JSON (default: the sequence's "
                   "skeleton.json, else extracted by the encoder)")
    p.add_argument("--target", action="append", required=True, metavar="SPEC",
                   help="bitrate=MBIT, d1=DB or y=DB, with ',geometry_only' to drop colour; "
                        "repeat for several")
    p.add_argument("--anchors", action="store_true", help="also the fixed-setting encodes")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--peak", type=float, default=1023.0, help="D1 peak (default 1023)")
    p.add_argument("--split", type=int, metavar="K", help="also the figures (landing, cost) "
                   "of the first K frames and of the rest, from the same encodes (e.g. the "
                   "frames the priors were tuned on and the held-out ones)")
    p.add_argument("--threads", type=int, default=1, help="encoder threads (the same "
                   "stream with any number; default 1)")
    p.add_argument("--json", metavar="FILE", help="write every figure here")
    p.add_argument("--quiet", action="store_true", help="no table")
    a = p.parse_args(argv)
    if a.loot:
        files = [loot_frame(i) for i in parse_frames(a.loot)]
        if any(f is None for f in files):
            raise SystemExit("bench_rate_control: the loot frames are not available")
    else:
        files = sorted(Path(a.sequence).glob("*.ply"))
    skel = a.skeleton
    if skel is None and a.sequence and (Path(a.sequence) / "skeleton.json").exists():
        skel = str(Path(a.sequence) / "skeleton.json")
    clouds = [read_ply(f) for f in files]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for spec in a.target:
            kw = {**parse_target(spec), "skeleton": skel, "threads": a.threads}
            try:
                row = {"target": spec, **run(files, clouds, Path(tmp) / "t.spc", a.fps, a.peak,
                                             kw)}
            except PccodecError as e:       # an unreachable target: say so, go on
                rows.append({"target": spec, "error": str(e)})
                print(f"{spec}: error: {e}", flush=True)
                continue
            rc = row["rate_control"]
            want = {"target_bitrate": ("mbit_per_s", None), "target_d1": ("d1_db", None),
                    "target_y": ("y_db", None)}
            for k, (col, _) in want.items():
                if k in kw:
                    got = row[col]
                    row[f"off_{k[7:]}"] = (got / kw[k] - 1) if k == "target_bitrate" \
                        else got - kw[k]
            if a.anchors:
                fixed = []
                for akw in anchors_for(rc):
                    base = {k: v for k, v in kw.items() if not k.startswith("target_")}
                    fixed.append({"setting": akw, **run(files, clouds, Path(tmp) / "a.spc",
                                                        a.fps, a.peak, {**base, **akw})})
                key = "y_db" if rc["colour_by"] is not None else "d1_db"
                row["anchors"] = fixed
                row["cost_vs_fixed"] = cost(row, fixed, key)
                if a.split:
                    row["split"] = {}
                    for name, lo, hi in (("first", 0, a.split), ("rest", a.split, len(files))):
                        r = part(row, lo, hi, a.fps, a.peak)
                        r["cost_vs_fixed"] = cost(r, [part(f, lo, hi, a.fps, a.peak)
                                                      for f in fixed], key)
                        for k, col in (("target_bitrate", "mbit_per_s"), ("target_d1", "d1_db"),
                                       ("target_y", "y_db")):
                            if k in kw:
                                r[f"off_{k[7:]}"] = (r[col] / kw[k] - 1 if k == "target_bitrate"
                                                     else r[col] - kw[k])
                        row["split"][f"{name} {lo + 1}-{hi}"] = r
            rows.append(row)
            if not a.quiet:
                _print(row)
    if a.json:
        Path(a.json).write_text(json.dumps({"source": a.loot or a.sequence, "rows": rows},
                                           indent=2, default=float) + "\n")
    return 0


def _print(row: dict) -> None:
    rc = row["rate_control"]
    off = ", ".join(f"{k[4:]} {v:+.4f}" for k, v in row.items() if k.startswith("off_"))
    print(f"{row['target']}: {row['mbit_per_s']:.3f} Mbit/s, D1 {row['d1_db']:.2f} dB"
          + (f", Y {row['y_db']:.2f} dB" if "y_db" in row else "")
          + f"; off: {off}; voxel size {rc['voxel_size']}, "
          f"tolerances {rc['tolerances']}, qps {rc['colour_qps']}; CPU {row['cpu_s']:.0f} s")
    for n in row["notes"]:
        print(f"  note: {n}")
    for w in row["warnings"]:
        print(f"  warning: {w}")
    for fx in row.get("anchors", []):
        print(f"  fixed {fx['setting']}: {fx['mbit_per_s']:.3f} Mbit/s, D1 {fx['d1_db']:.2f} dB"
              + (f", Y {fx['y_db']:.2f} dB" if "y_db" in fx else ""))
    if row.get("cost_vs_fixed") is not None:
        print(f"  cost against the fixed settings at the same quality: "
              f"{100 * row['cost_vs_fixed']:+.2f} %")
    for name, r in row.get("split", {}).items():
        c = r["cost_vs_fixed"]
        print(f"  frames {name}: {r['mbit_per_s']:.3f} Mbit/s, D1 {r['d1_db']:.2f} dB"
              + (f", Y {r['y_db']:.2f} dB" if "y_db" in r else "") + "; off: "
              + ", ".join(f"{k[4:]} {v:+.4f}" for k, v in r.items() if k.startswith("off_"))
              + ("" if c is None else f"; cost {100 * c:+.2f} %"))
    sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(main())

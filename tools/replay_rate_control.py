#!/usr/bin/env python3
"""Tune the geometry rate control without re-encoding: record, then replay.

--record: encode the frames (geometry only) at each fixed --tolerances value and store every
frame's bytes, type and D1 squared error (against its input) in a table (JSON; tolerances
already in it are skipped). --replay: run pccodec.rate_control's controller over the table
for each --target, each frame costing what the table says at the tolerance the controller
picks (log-linear between the recorded tolerances), and print where it lands and its cost
against fixed tolerances at the same D1 (as tools/bench_rate_control.py --anchors does on
real encodes). A replay takes milliseconds, so the priors of rate_control.py (GROWTH_BYTES,
GROWTH_MSE, LEVEL_BAND) can be tried by the dozen; --frame-costs prints what the priors are
measured from: each predicted frame's bytes and error over the mean of the others'.

Frames interact a little in a real stream (context carry, the GOP decision), so a replay is
a guide: the figures of docs/encoder-presets.md come from bench_rate_control.py.

examples:
  tools/replay_rate_control.py --record --loot 1:16 --skeleton s.json --tolerances 2,3 \\
      --table sweep.json
  tools/replay_rate_control.py --replay --table sweep.json --target bitrate=5 --target d1=68
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from unittest import mock

from benchlib import parse_frames  # (importing benchlib puts the repository on sys.path)

import numpy as np

import pccodec
from pccodec import rate_control as rc
from pccodec.datasets import loot_frame
from pccodec.ply import read_ply


def record(files, skeleton, tolerances, table: Path, fps: float, quiet: bool) -> None:
    clouds = [read_ply(f) for f in files]
    out = json.loads(table.read_text()) if table.exists() else {}
    for t in tolerances:
        if f"{t:.4f}" in out:
            continue
        spc = table.with_suffix(f".t{t:.3f}.spc")
        t0 = time.process_time()
        s = pccodec.encode(files, spc, geometry_only=True, tolerance=t, skeleton=skeleton,
                           fps=fps)
        with pccodec.open(spc) as r:
            mse = [rc._d1_mse(c.positions, f.positions) for f, c in zip(r, clouds)]
        out[f"{t:.4f}"] = {"bytes": [r.total_bytes for r in s.reports],
                           "types": [r.frame_type for r in s.reports], "mse": mse,
                           "cpu_s": time.process_time() - t0}
        table.write_text(json.dumps(out) + "\n")
        spc.unlink()
        if not quiet:
            print(f"tolerance {t:g}: {s.bytes:,} bytes, CPU {out[f'{t:.4f}']['cpu_s']:.0f} s",
                  flush=True)


class Table:
    def __init__(self, path: Path, peak: float, fps: float) -> None:
        d = json.loads(path.read_text())
        self.tols = np.array(sorted(float(k) for k in d))
        if len(self.tols) < 2:
            raise SystemExit("replay_rate_control: the table needs two tolerances or more")
        rows = [d[f"{t:.4f}"] for t in self.tols]
        self.bytes = np.array([r["bytes"] for r in rows], float)
        self.mse = np.array([r["mse"] for r in rows], float)
        self.types = rows[0]["types"]
        self.n, self.peak, self.fps = len(self.types), peak, fps

    def at(self, table: np.ndarray, j: int, t: float) -> float:
        """Frame j's figure at tolerance t: log-linear in t, extrapolated past the ends."""
        if self.types[j] == 0:
            return float(table[0, j])
        y = np.log(np.maximum(table[:, j], 1e-12))
        i = int(np.clip(np.searchsorted(self.tols, t) - 1, 0, len(self.tols) - 2))
        s = (y[i + 1] - y[i]) / (self.tols[i + 1] - self.tols[i])
        return float(np.exp(y[i] + s * (t - self.tols[i])))

    def figures(self, tols: list[float]) -> tuple[float, float]:
        """Mbit/s and D1 PSNR of the sequence coded at these per-frame tolerances."""
        b = sum(self.at(self.bytes, j, t) for j, t in enumerate(tols))
        m = np.mean([self.at(self.mse, j, t) for j, t in enumerate(tols)])
        return b * 8 * self.fps / self.n / 1e6, 10 * math.log10(3 * self.peak ** 2 / m)


def replay(tab: Table, kind: str, value: float) -> dict:
    targets = rc.Targets(bitrate=value if kind == "bitrate" else None,
                         d1=value if kind == "d1" else None, peak=tab.peak)
    c = rc.RateController(targets, tab.n, tab.fps, 32)
    c.plan = rc.Plan(1.0, "d1" if kind == "d1" else "rate", None, 0)
    c._key_bytes = float(tab.bytes[0, 0])
    chosen, now = [], {}
    with mock.patch.object(rc, "_d1_mse", lambda a, b: now["mse"]), \
            mock.patch.object(rc, "_centres", lambda g, v: v):
        for j in range(tab.n):
            o = SimpleNamespace(tolerance=0.0, colour_qp=0)
            c.before(o)
            t = 0.0 if tab.types[j] == 0 else o.tolerance
            now["mse"] = tab.at(tab.mse, j, t)
            c.after(SimpleNamespace(frame_type=tab.types[j], bytes={},
                                    total_bytes=tab.at(tab.bytes, j, t),
                                    decoded=(None, None)), None, None, None)
            chosen.append(t)
    rate, d1 = tab.figures(chosen)
    pred = [t for t, k in zip(chosen, tab.types) if k]
    mean = float(np.mean(pred))
    lo = max([x for x in set(pred) if x <= mean] or [min(pred)])
    hi = min([x for x in set(pred) if x >= mean] or [max(pred)])
    if hi == lo:
        hi = min(x for x in rc.TOLERANCES if x > lo)
    (ra, qa), (rb, qb) = (tab.figures([t if k else 0.0 for k in tab.types]) for t in (lo, hi))
    lr = math.log(ra) + (d1 - qa) * (math.log(rb) - math.log(ra)) / (qb - qa)
    return {"target": f"{kind}={value:g}", "mbit_per_s": rate, "d1_db": d1,
            "off": rate / value - 1 if kind == "bitrate" else d1 - value,
            "cost_vs_fixed": rate / math.exp(lr) - 1, "fixed": [lo, hi], "tolerances": chosen}


def frame_costs(tab: Table) -> None:
    for i, t in enumerate(tab.tols):
        pred = [j for j, k in enumerate(tab.types) if k]
        for name, table in (("bytes", tab.bytes), ("D1 error", tab.mse)):
            v = table[i, pred]
            rel = [math.log(x / np.mean(np.delete(v, n))) for n, x in enumerate(v)]
            print(f"tolerance {t:g}, {name}: ln(frame / mean of the others) = "
                  + " ".join(f"{r:+.2f}" for r in rel))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    m = p.add_mutually_exclusive_group(required=True)
    m.add_argument("--record", action="store_true", help="encode at fixed tolerances")
    m.add_argument("--replay", action="store_true", help="replay the controller on --table")
    m.add_argument("--frame-costs", action="store_true", help="print the per-frame costs "
                   "the priors are measured from")
    p.add_argument("--table", required=True, metavar="FILE", help="the per-frame table (JSON)")
    p.add_argument("--loot", metavar="A:B", help="--record: loot frame numbers (end excluded)")
    p.add_argument("--sequence", metavar="DIR", help="--record: a folder of PLY frames")
    p.add_argument("--skeleton", metavar="FILE", help="--record: skeleton JSON")
    p.add_argument("--tolerances", default="2,3", help="--record: comma-separated (default 2,3)")
    p.add_argument("--target", action="append", metavar="SPEC",
                   help="--replay: bitrate=MBIT or d1=DB; repeat for several")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--peak", type=float, default=1023.0, help="D1 peak (default 1023)")
    p.add_argument("--json", metavar="FILE", help="--replay: write every figure here")
    p.add_argument("--quiet", action="store_true", help="no output but --json")
    a = p.parse_args(argv)
    table = Path(a.table)
    if a.record:
        if a.loot:
            files = [loot_frame(i) for i in parse_frames(a.loot)]
            if any(f is None for f in files):
                raise SystemExit("replay_rate_control: the loot frames are not available")
        elif a.sequence:
            files = sorted(Path(a.sequence).glob("*.ply"))
        else:
            raise SystemExit("replay_rate_control: --record needs --loot or --sequence")
        record(files, a.skeleton, [float(x) for x in a.tolerances.split(",")], table, a.fps,
               a.quiet)
        return 0
    tab = Table(table, a.peak, a.fps)
    if a.frame_costs:
        frame_costs(tab)
        return 0
    rows = []
    for spec in a.target or []:
        kind, _, v = spec.partition("=")
        if kind not in ("bitrate", "d1"):
            raise SystemExit(f"replay_rate_control: unknown target {spec!r}")
        r = replay(tab, kind, float(v))
        rows.append(r)
        if not a.quiet:
            print(f"{r['target']}: {r['mbit_per_s']:.3f} Mbit/s, D1 {r['d1_db']:.2f} dB, off "
                  f"{r['off']:+.4f}; cost {100 * r['cost_vs_fixed']:+.2f} % against fixed "
                  f"tolerances {r['fixed'][0]:.3g}/{r['fixed'][1]:.3g}; tolerances "
                  + " ".join(f"{t:.2f}" for t in r["tolerances"]))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

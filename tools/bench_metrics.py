#!/usr/bin/env python3
"""Speed and memory of pccodec.metrics.compute_metrics on a pair of loot frames.

Runs compute_metrics(A, B) as spc-metrics does by default: colour, normals of A estimated (PCA over
12 neighbours), pc_error's options. A and B are two shared loot frames (default loot_0001 against
loot_0002, about 780k points each), read once; the kernels are compiled or loaded on a small part
first, so the figures are the call alone. Printed per repetition: wall seconds, CPU seconds of
the process (all its threads) and the growth of its resident memory during the call (sampled every
2 ms). On a machine shared with other work the wall time is inflated: read the CPU time then.

Example: tools/bench_metrics.py --frames 1,2 --repeat 3 --json out.json
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from benchlib import dump_json, peak_rss, print_table

from pccodec.datasets import loot_frame
from pccodec.metrics import compute_metrics
from pccodec.ply import read_ply


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_metrics", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", default="1,2", help="two loot frame numbers: A,B (default 1,2)")
    ap.add_argument("--repeat", type=int, default=3, help="calls to time (default 3)")
    ap.add_argument("--workers", type=int, default=-1,
                    help="k-d tree threads for the normals (default -1: all cores)")
    ap.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    a = ap.parse_args(argv)
    try:
        ia, ib = (int(v) for v in a.frames.split(","))
    except ValueError:
        print("bench_metrics: error: --frames takes two numbers, e.g. 1,2", file=sys.stderr)
        return 2
    paths = [loot_frame(ia), loot_frame(ib)]
    if any(p is None for p in paths):
        print("bench_metrics: error: the shared loot frames are not available", file=sys.stderr)
        return 2
    ca, cb = (read_ply(p) for p in paths)
    compute_metrics(ca.positions[:4000], cb.positions[:4000], colours_a=ca.colours[:4000],
                    colours_b=cb.colours[:4000])        # warm-up: compile or load the kernels
    rows = []
    for rep in range(a.repeat):
        with peak_rss() as mem:
            t0, c0 = time.perf_counter(), time.process_time()
            m = compute_metrics(ca.positions, cb.positions, colours_a=ca.colours,
                                colours_b=cb.colours, workers=a.workers)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rows.append({"pair": f"loot_{ia:04d} / loot_{ib:04d}", "run": rep + 1,
                     "points_a": len(ca), "points_b": len(cb), "wall_s": wall, "cpu_s": cpu,
                     "rss_growth_mib": mem["delta"] / 2**20, "d1_psnr": m.d1_psnr,
                     "d2_psnr": m.d2_psnr, "y_psnr": m.colour_psnr("y")})
    print_table(rows, [("pair", "pair", "s"), ("run", "run", "d"), ("wall_s", "wall s", ".2f"),
                       ("cpu_s", "cpu s", ".2f"), ("rss_growth_mib", "RSS growth MiB", ".0f"),
                       ("d1_psnr", "D1 dB", ".4f"), ("d2_psnr", "D2 dB", ".4f"),
                       ("y_psnr", "Y dB", ".4f")])
    print(f"median: wall {np.median([r['wall_s'] for r in rows]):.2f} s, "
          f"cpu {np.median([r['cpu_s'] for r in rows]):.2f} s")
    dump_json(rows, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

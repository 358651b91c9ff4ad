"""Benchmark the octree geometry coder on the shared loot frames, beside TMC13's anchors.

For each frame: bits per input point, encode and decode seconds (after numba warm-up) and the
decoder's peak memory (measured in a fresh child process that only decodes). Frames come from
`pccodec.datasets.loot_frame` (needs the shared data folder).

Example:  .venv/bin/python tools/bench_geometry.py --frames 1:3
"""
from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time

import numpy as np
from tqdm import tqdm

from pccodec.datasets import loot_frame, shared_dir
from pccodec.errors import PccodecError
from pccodec.geometry.octree_decoder import decode_geometry
from pccodec.geometry.octree_encoder import encode_geometry
from pccodec.ply import read_ply

_CHILD = """
import sys, time, numpy as np
def rss(field):
    for line in open('/proc/self/status'):
        if line.startswith(field):
            return int(line.split()[1]) / 1024
from pccodec.geometry.octree_decoder import decode_geometry
path, depth, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
payload = open(path, 'rb').read()
decode_geometry(payload, depth, n)          # loads the numba cache, reaches steady state
base = rss('VmRSS')
decode_geometry(payload, depth, n)
print(base, rss('VmHWM'))
"""


def _anchors() -> dict[str, dict]:
    sd = shared_dir()
    path = sd / "anchors" / "anchors.csv" if sd else None
    if path is None or not path.exists():
        return {}
    with open(path, newline="") as f:
        return {r["frame"]: r for r in csv.DictReader(f)
                if r["codec"] == "tmc13-v23" and r["setting"] == "lossless geometry"}


def _frames(spec: str) -> list[int]:
    a, _, b = spec.partition(":")
    lo, hi = int(a), int(b or a)
    if not 1 <= lo <= hi <= 30:
        raise SystemExit(f"bench_geometry: error: --frames {spec!r}: need 1 <= A <= B <= 30")
    return list(range(lo, hi + 1))


def _decoder_memory(payload: bytes, depth: int, n: int) -> tuple[float, float]:
    with tempfile.NamedTemporaryFile(suffix=".geo") as f:
        f.write(payload)
        f.flush()
        out = subprocess.run([sys.executable, "-c", _CHILD, f.name, str(depth), str(n)],
                             capture_output=True, text=True, check=True)
    base, peak = map(float, out.stdout.split())
    return peak - base, peak


def _time(fn, repeats: int) -> tuple[float, float, object]:
    """Best wall and best CPU seconds of `repeats` runs (CPU time is what other jobs on a shared
    machine disturb least), and the result."""
    wall, cpu, res = float("inf"), float("inf"), None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        res = fn()
        wall = min(wall, time.perf_counter() - t)
        cpu = min(cpu, time.process_time() - c)
    return wall, cpu, res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="bench_geometry", description=__doc__.split("\n\n")[0],
        epilog="Bits per point = payload bytes x 8 / input points. Times are the best of "
               "--repeats runs on this machine (other jobs make them noisy).")
    ap.add_argument("--frames", default="1:3", help="loot frames A:B, inclusive, 1..30 "
                    "(default 1:3)")
    ap.add_argument("--depth", type=int, default=10, help="octree depth (loot is 10-bit)")
    ap.add_argument("--repeats", type=int, default=2, help="timing runs per frame (best kept)")
    ap.add_argument("--no-memory", action="store_true", help="skip the child-process "
                    "decoder memory measurement (saves ~2 s per frame)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    frames = _frames(args.frames)
    if shared_dir() is None:
        print("bench_geometry: error: shared loot frames not available", file=sys.stderr)
        return 1
    anchors = _anchors()
    warm = np.unique(np.random.default_rng(0).integers(0, 64, (3000, 3)), axis=0)
    decode_geometry(encode_geometry(warm, 6)[0], 6, len(warm))        # numba warm-up
    rows = []
    try:
        for i in tqdm(frames, disable=args.quiet or not sys.stderr.isatty(), unit="frame"):
            v = read_ply(loot_frame(i)).positions.astype(np.int64)
            te, ce, (payload, order) = _time(lambda: encode_geometry(v, args.depth),
                                             args.repeats)
            td, cd, out = _time(lambda: decode_geometry(payload, args.depth, len(v)),
                                args.repeats)
            if not np.array_equal(out, v[order]):
                print(f"bench_geometry: error: frame {i} does not round-trip", file=sys.stderr)
                return 1
            name = f"loot_{i:04d}"
            a = anchors.get(name, {})
            row = {"frame": name, "points": len(v), "bytes": len(payload),
                   "bpp": len(payload) * 8 / len(v), "enc_s": te, "dec_s": td,
                   "enc_cpu_s": ce, "dec_cpu_s": cd,
                   "tmc13_bpp": float(a["bpp"]) if a else None,
                   "tmc13_enc_s": float(a["enc_s"]) if a and a["enc_s"] else None,
                   "tmc13_dec_s": float(a["dec_s"]) if a and a["dec_s"] else None}
            if not args.no_memory:
                row["dec_mem_mib"], row["dec_rss_peak_mib"] = _decoder_memory(
                    payload, args.depth, len(v))
            rows.append(row)
    except PccodecError as e:
        print(f"bench_geometry: error: {e}", file=sys.stderr)
        return 1
    mean = {k: float(np.mean([r[k] for r in rows]))
            for k in ("bpp", "enc_s", "dec_s", "enc_cpu_s", "dec_cpu_s")}
    tm = [r["tmc13_bpp"] for r in rows if r["tmc13_bpp"] is not None]
    mean["tmc13_bpp"] = float(np.mean(tm)) if len(tm) == len(rows) else None
    if args.json:
        print(json.dumps({"frames": rows, "mean": mean}, indent=1))
        return 0
    f = lambda x, p=3: "-" if x is None else f"{x:.{p}f}"          # noqa: E731
    print(f"{'frame':<10} {'points':>8} {'bytes':>7} {'bpp':>7} {'TMC13':>7} {'enc s':>6} "
          f"{'cpu':>6} {'TMC13':>6} {'dec s':>6} {'cpu':>6} {'TMC13':>6} {'dec MiB':>8}")
    for r in rows:
        print(f"{r['frame']:<10} {r['points']:>8} {r['bytes']:>7} {f(r['bpp'], 4):>7} "
              f"{f(r['tmc13_bpp'], 4):>7} {f(r['enc_s']):>6} {f(r['enc_cpu_s']):>6} "
              f"{f(r['tmc13_enc_s'], 2):>6} {f(r['dec_s']):>6} {f(r['dec_cpu_s']):>6} "
              f"{f(r['tmc13_dec_s'], 2):>6} {f(r.get('dec_mem_mib'), 0):>8}")
    print(f"{'mean':<10} {'':>8} {'':>7} {f(mean['bpp'], 4):>7} {f(mean['tmc13_bpp'], 4):>7} "
          f"{f(mean['enc_s']):>6} {f(mean['enc_cpu_s']):>6} {'':>6} {f(mean['dec_s']):>6} "
          f"{f(mean['dec_cpu_s']):>6}")
    print("s = wall seconds, cpu = CPU seconds of this process (best of --repeats); dec MiB = "
          "extra resident memory of a child process while it decodes (beyond its imports).")
    return 0


if __name__ == "__main__":
    sys.exit(main())

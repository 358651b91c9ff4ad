#!/usr/bin/env python3
"""Scale-out benchmark: loot frames coded in segments by 1 and by 2 Dask workers (same run,
same settings), and the scheduler's overhead per task (docs/scale-out.md)."""
from __future__ import annotations

import argparse
import json
import logging
import lzma
import os
import sys
import tempfile
import time
from pathlib import Path

TOOLS = Path(__file__).resolve().parent
ROOT = TOOLS.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchlib import parse_frames  # noqa: E402
from pccodec.datasets import shared_dir  # noqa: E402

DESCRIPTION = """\
Unpack loot frames (../shared/data/loot/*.ply.xz) into a temporary folder, then for each worker
count start a Dask LocalCluster of that many worker processes (loopback), warm every worker up
(numba loads its cached kernels once per process), and run spc-encode's segmented encode of the
frames on it with the same settings. Prints wall-clock time per phase (scan, encode, join), the
speed-up of N workers over 1, each segment's cost (read, skeleton extraction, coding, process
CPU time), and the scheduler's overhead per task (round trips of empty tasks). The machine's
load average before and after is printed with the figures: wall-clock ratios measured while
other work runs are noisy.
"""
EPILOG = """\
examples:
  tools/bench_scaleout.py                          # loot 1-30, segments of 15, 1 and 2 workers
  tools/bench_scaleout.py --frames 1:11 --segment 5 --workers 1,2 --json
"""


def unpack(frames: list[int], into: Path) -> list[Path]:
    sd = shared_dir()
    if sd is None:
        raise SystemExit("bench_scaleout: no ../shared/data/loot here")
    out = []
    for i in frames:
        src = sd / "data" / "loot" / f"loot_{i:04d}.ply.xz"
        dst = into / f"loot_{i:04d}.ply"
        with lzma.open(src) as fin, open(dst, "wb") as fout:
            while chunk := fin.read(1 << 22):
                fout.write(chunk)
        out.append(dst)
    return out


def _warm(path: str) -> float:
    """On a worker: code two frames once, so that the run measures coding, not kernel loading."""
    import tempfile as tf

    import pccodec
    t = time.perf_counter()
    with tf.TemporaryDirectory() as d:
        pccodec.encode([path, path], Path(d) / "w.spc", voxel_size=8, threads=1)
    return time.perf_counter() - t


def _noop(x: int) -> int:
    return x


def scheduler_overhead(client, tasks: int) -> dict:
    """Seconds per task of empty tasks: submitted at once (throughput) and one at a time
    (round trip)."""
    t = time.perf_counter()
    client.gather(client.map(_noop, range(tasks), pure=False))
    batch = (time.perf_counter() - t) / tasks
    t = time.perf_counter()
    for i in range(20):
        client.submit(_noop, i, pure=False).result()
    return {"per_task_batch_s": batch, "round_trip_s": (time.perf_counter() - t) / 20}


def run(files: list[Path], workers: int, segment: int, out: Path, quiet: bool) -> dict:
    import distributed

    from pccodec.scaleout.run import encode_segmented
    t = time.perf_counter()
    share = max(1, (os.cpu_count() or 1) // workers)
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=logging.ERROR,
                                  env={"NUMBA_NUM_THREADS": str(share)}) as c, \
            distributed.Client(c) as client:
        start = time.perf_counter() - t
        warm = client.run(_warm, str(files[0]))
        over = scheduler_overhead(client, 200)
        c0 = time.process_time()
        s = encode_segmented(files, out, segment=segment, scheduler=c.scheduler_address,
                             threads=1,
                             progress=None if quiet else lambda st, d, n: print(
                                 f"\r{workers} worker(s): {st} {d}/{n}", end="",
                                 file=sys.stderr))
        client_cpu = time.process_time() - c0
    if not quiet:
        print(file=sys.stderr)
    return {"workers": workers, "cluster_start_s": start, "warm_up_s": sorted(warm.values()),
            "seconds": s.seconds, "phases": s.phase_seconds, "client_cpu_s": client_cpu,
            "bytes": s.bytes, "segments": s.segment_seconds, "restarted": s.restarted,
            "scheduler": over}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_scaleout", description=DESCRIPTION, epilog=EPILOG,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", default="1:31", help="loot frames A:B (B excluded; default 1:31)")
    ap.add_argument("--segment", type=int, default=15, help="frames per segment (default 15)")
    ap.add_argument("--workers", default="1,2", help="worker counts to run (default 1,2)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress")
    a = ap.parse_args(argv)
    counts = [int(x) for x in a.workers.split(",")]
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_scaleout") as tmp:
        files = unpack(parse_frames(a.frames), Path(tmp))
        runs = [run(files, n, a.segment, Path(tmp) / f"out{n}.spc", a.quiet or a.json)
                for n in counts]
        same = len({(Path(tmp) / f"out{n}.spc").read_bytes() for n in counts}) == 1
    result = {"frames": a.frames, "segment": a.segment, "cpus": os.cpu_count(),
              "load_before": load0, "load_after": os.getloadavg(), "same_bytes": same,
              "runs": runs,
              "speedup": {r["workers"]: runs[0]["phases"]["encode"] / r["phases"]["encode"]
                          for r in runs}}
    if a.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"loot {a.frames}, segments of {a.segment}, {os.cpu_count()} CPUs; load average "
          f"before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after "
          f"{result['load_after'][0]:.2f} {result['load_after'][1]:.2f} "
          f"{result['load_after'][2]:.2f}; outputs identical: {same}")
    for r in runs:
        ph = r["phases"]
        print(f"{r['workers']} worker(s): start {r['cluster_start_s']:.1f} s, warm-up "
              f"{max(r['warm_up_s']):.1f} s; scan {ph['scan']:.1f} s, encode {ph['encode']:.1f} "
              f"s, join {ph['join']:.2f} s; speed-up of the encode "
              f"{result['speedup'][r['workers']]:.2f}x; scheduler "
              f"{1e3 * r['scheduler']['per_task_batch_s']:.2f} ms/task in a batch, "
              f"{1e3 * r['scheduler']['round_trip_s']:.2f} ms round trip")
        for g in r["segments"]:
            print(f"    segment {g['first']:>3} ({g['frames']} frames, {g['frames_read']} read): "
                  f"wall read {g['read']:.1f} s, skeleton {g['skeleton']:.1f} s, coding "
                  f"{g['encode']:.1f} s; CPU read {g['cpu_read']:.1f} s, skeleton "
                  f"{g['cpu_skeleton']:.1f} s, coding {g['cpu_encode']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

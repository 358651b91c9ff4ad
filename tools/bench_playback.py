#!/usr/bin/env python3
"""Playback benchmark: how fast streams decode as a player runs them, and where the time goes.

For each STREAM (.spc) it prints
  * delivered frames/s: pccodec.open(STREAM, threads=N) iterated front to back, frames decoding
    in parallel as the reader's frame threads allow, wall clock over the whole sequence, with
    the process CPU time per frame beside it (the figure to trust on a loaded machine);
  * first-frame latency: wall time from open() to the first decoded frame;
  * bytes, and bytes relative to --baseline (the same frames in the default profile);
  * CPU time per frame by stage, from a second, single-threaded pass: geometry entropy
    decoding, colour decoding, skinning weights, skinning, voxelising (after skinning and after
    block motion), block motion, colour carrying, and the rest (chunk parsing, checks, copies).
Then the command that reproduces it. Run it with NUMBA_NUM_THREADS=1 on a shared machine; the
stage pass needs the decoder's kernels compiled (the first STREAM's warm-up frame does it).

  NUMBA_NUM_THREADS=1 python tools/bench_playback.py fast.spc --baseline default.spc --threads 2
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections import defaultdict
from pathlib import Path

from benchlib import dump_json, print_table

import pccodec
import pccodec.motion.block_motion as block_motion
import pccodec.motion.predict as predict
import pccodec.sequence_common as sequence_common
import pccodec.sequence_decoder as sequence_decoder

# (module, function name, stage)
STAGES = [(sequence_decoder, "decode_fast_geometry", "geometry"),
          (sequence_decoder, "decode_geometry", "geometry"),
          (sequence_decoder, "decode_fast_colours", "colour"),
          (sequence_decoder, "decode_colours", "colour"),
          (sequence_common, "reference_skin", "skin weights"),
          (predict, "skin_voxels", "skinning"),
          (predict, "voxelise", "voxelising"),
          (block_motion, "voxelise", "voxelising"),
          (sequence_decoder, "apply_block_motion", "block motion"),
          (sequence_decoder, "block_index", "block motion"),
          (sequence_decoder, "carry_colours", "carry")]
STAGE_NAMES = ["geometry", "colour", "skin weights", "skinning", "voxelising", "block motion",
               "carry", "other"]


class _StageClock:
    """Process time spent inside each stage's functions (outermost call only)."""

    def __init__(self) -> None:
        self.t = defaultdict(float)
        self._depth = 0
        self._saved = []

    def __enter__(self) -> "_StageClock":
        for mod, name, stage in STAGES:
            f = getattr(mod, name)
            self._saved.append((mod, name, f))
            setattr(mod, name, self._wrap(f, stage))
        return self

    def _wrap(self, f, stage):
        def timed(*a, **k):
            self._depth += 1
            t0 = time.process_time()
            try:
                return f(*a, **k)
            finally:
                self._depth -= 1
                if self._depth == 0:
                    self.t[stage] += time.process_time() - t0
        return timed

    def __exit__(self, *exc) -> None:
        for mod, name, f in self._saved:
            setattr(mod, name, f)


def stage_pass(path: Path) -> dict:
    """CPU seconds per frame by stage, one frame at a time (threads=1)."""
    with pccodec.open(path) as r:           # warm-up: compile / load the kernels
        next(iter(r))
    t0 = time.process_time()
    with _StageClock() as clock, pccodec.open(path) as r:
        n = sum(1 for _ in r)
    total = time.process_time() - t0
    per = {s: clock.t.get(s, 0.0) / n for s in STAGE_NAMES[:-1]}
    per["other"] = total / n - sum(per.values())
    return {"frames": n, "cpu_per_frame": total / n, "stages": per}


def playback_pass(path: Path, threads: int) -> dict:
    t0, c0 = time.perf_counter(), time.process_time()
    first = None
    with pccodec.open(path, threads=threads) as r:
        n = 0
        for _ in r:
            n += 1
            if first is None:
                first = time.perf_counter() - t0
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"frames": n, "wall_s": wall, "fps": n / wall, "first_frame_s": first,
            "cpu_per_frame_s": cpu / n, "fps_from_cpu_2_cores": 2 * n / cpu}


def y_psnr(path: Path, sources: list[Path]) -> float | None:
    """Luma PSNR (BT.709, 0..255) of the sequence on the coded points: the decoded colour of
    each voxel against its input colour (duplicates merged), frames whose voxels are the
    input's (lossless geometry); None when no frame is."""
    import numpy as np

    from pccodec.metrics.colour import rgb_to_ycbcr_bt709
    from pccodec.morton import morton_codes
    from pccodec.ply import read_ply
    from pccodec.voxelize import merge_duplicates
    mses = []
    with pccodec.open(path) as r:
        h = r.header
        for f, src in zip(r, sources):
            pc = read_ply(src)
            vox = np.rint((pc.positions - np.array(h.origin)) / h.voxel_size).astype(np.int64)
            vox, col = merge_duplicates(vox, pc.colours)
            a, b = morton_codes(vox), morton_codes(f.voxels)
            oa = np.argsort(a)
            if f.colours is None or not np.array_equal(a[oa], np.sort(b)):
                continue
            d = (rgb_to_ycbcr_bt709(col[oa])[:, 0]
                 - rgb_to_ycbcr_bt709(f.colours[np.argsort(b)])[:, 0])
            mses.append(float(np.mean(d * d)))
    if not mses:
        return None
    return 10 * np.log10(255.0 ** 2 / max(np.mean(mses), 1e-12))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("streams", nargs="+", type=Path, metavar="STREAM")
    p.add_argument("--baseline", type=Path, help="the same frames in the default profile")
    p.add_argument("--threads", type=int, default=2, help="frame threads (default 2)")
    p.add_argument("--no-stages", action="store_true", help="skip the per-stage pass")
    p.add_argument("--source", metavar="DIR",
                   help="the input PLY frames (a directory, natural order): also report the "
                        "luma PSNR on the coded points of lossless-geometry streams")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON ('-': stdout)")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the JSON")
    a = p.parse_args(argv)
    base = a.baseline.stat().st_size if a.baseline else None
    rows = []
    for s in a.streams:
        row = {"stream": s.name, "bytes": s.stat().st_size,
               "vs_baseline": s.stat().st_size / base if base else None}
        if not a.no_stages:
            row.update(stage_pass(s))
        row.update(playback_pass(s, a.threads))
        if a.source:
            from pccodec.sequence_input import resolve_input
            row["y_psnr"] = y_psnr(s, [Path(x) for x in resolve_input(a.source, None, None)])
        rows.append(row)
    if not a.quiet:
        print_table(rows, [("stream", "stream", "s"), ("bytes", "bytes", ",d"),
                           ("vs_baseline", "vs default", ".3f"), ("fps", "f/s", ".2f"),
                           ("fps_from_cpu_2_cores", "f/s (2 cores, from CPU)", ".2f"),
                           ("first_frame_s", "first frame s", ".2f"),
                           ("cpu_per_frame_s", "CPU s/frame", ".3f"),
                           ("y_psnr", "Y-PSNR dB", ".2f")])
        if not a.no_stages:
            print("\nCPU ms per frame by stage (threads=1):")
            print_table([{"stream": r["stream"], **{k: 1000 * v for k, v in r["stages"].items()}}
                         for r in rows], [("stream", "stream", "s")]
                        + [(k, k, ".1f") for k in STAGE_NAMES])
        print("\ncommand: " + " ".join(shlex.quote(x) for x in [sys.executable, *sys.argv]))
    if a.json == "-":
        print(json.dumps({"rows": rows, "command": sys.argv}, indent=2, default=float))
    elif a.json:
        dump_json({"rows": rows, "command": sys.argv}, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

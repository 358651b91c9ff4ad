"""spc-decode: a .spc stream → one binary PLY per frame."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import InputError
from ..ply import write_ply
from ..sequence_decoder import SpcReader
from .common import Progress, default_threads, formatter, print_json, run

DESCRIPTION = """\
Decode a .spc stream into binary PLY frames (named after the encoder's input frames when the
stream records them), in the input's units. --frames A:B decodes a range, starting from the
nearest key frame; --max-depth D stops the octree at level D (a coarser preview).
--threads N decodes N frames at once (default: the CPU count, at most 4); the output is the
same for any N, and each extra thread needs about one more frame's decoding memory.
"""
EPILOG = """\
examples:
  spc-decode seq.spc -o decoded/
  spc-decode seq.spc -o preview/ --frames 10:20 --max-depth 7
"""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="spc-decode", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=formatter)
    p.add_argument("input", metavar="IN.spc")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for the PLYs")
    p.add_argument("--frames", metavar="A:B", help="frame range, Python-style (B exclusive)")
    p.add_argument("--max-depth", type=int, metavar="D", help="octree level of detail")
    p.add_argument("--threads", type=int, metavar="N", default=default_threads(),
                   help="frames decoded at once (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")
    return p


def parse_range(spec: str | None, n: int) -> range:
    if spec is None:
        return range(n)
    try:
        a, _, b = spec.partition(":")
        start = int(a) if a else 0
        stop = int(b) if b else n
        if not _:
            stop = start + 1
    except ValueError:
        raise InputError(f"--frames must look like A:B, got {spec!r}") from None
    start, stop = max(start, 0), min(stop, n)
    if start >= stop:
        raise InputError(f"--frames {spec} selects no frame of {n}")
    return range(start, stop)


def body(a: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    with SpcReader(a.input, max_depth=a.max_depth, threads=a.threads) as r:
        frames = parse_range(a.frames, len(r))
        out = Path(a.output)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"{out}: cannot create: {e.strerror}") from None
        prog = Progress(a.quiet or a.json)
        points, written = 0, []
        for k, f in enumerate(r.frames(frames.start, frames.stop)):
            name = r.frame_name(f.index)
            write_ply(out / name, f.positions, f.colours)
            points += len(f)
            written.append(name)
            prog("decode", k + 1, len(frames))
        prog.close()
    dt = time.perf_counter() - t0
    if a.json:
        print_json({"frames": len(written), "points": points, "seconds": dt,
                    "frames_per_second": len(written) / dt, "output": str(out),
                    "files": written})
    elif not a.quiet:
        print(f"{a.input}: {len(written)} frames, {points:,} points → {out}/ "
              f"({len(written) / dt:.2f} frames/s)", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run("spc-decode", body, parser(), argv)


if __name__ == "__main__":
    sys.exit(main())

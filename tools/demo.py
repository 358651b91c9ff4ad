#!/usr/bin/env python3
"""`make demo`: make a short walking-person sequence (MakeHuman body + CMU motion capture,
shipped in assets/), encode it intra-only and with skeleton-driven predicted frames, decode it,
check the decode is lossless, and print what that achieved."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import pccodec  # noqa: E402
from pccodec.cli.common import default_threads  # noqa: E402
from pccodec.ply import read_ply  # noqa: E402
from pccodec.synth.sequence import make_sequence  # noqa: E402


def _voxel_set(v: np.ndarray) -> set:
    return set(map(tuple, np.asarray(v, dtype=np.int64).tolist()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "demo-out"), help="work folder (default demo-out/)")
    ap.add_argument("--frames", type=int, default=10, help="frames to generate (default 10)")
    ap.add_argument("--bits", type=int, default=9, help="grid bits of the sample (default 9)")
    ap.add_argument("--threads", type=int, default=default_threads(),
                    help="encoder motion threads and decoder frame threads (default: "
                         "%(default)s; the streams do not depend on it)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    seq_dir = out / f"walk-{a.frames}f-{a.bits}b"
    if not (seq_dir / "skeleton.json").exists():
        print(f"generating a {a.frames}-frame walking sequence ({a.bits}-bit grid) in {seq_dir}/")
        make_sequence("makehuman", out_dir=seq_dir, frames=a.frames, bits=a.bits, seed=1,
                      png=True)
    files = sorted(seq_dir.glob("frame_*.ply"))
    clouds = [read_ply(f) for f in files]
    points = sum(len(c) for c in clouds)
    print(f"sample: {len(files)} frames, {points / len(files):,.0f} points per frame, colour, "
          f"{a.threads} thread(s)\n(first run compiles the numba kernels; they are cached "
          "afterwards)")

    rows = []
    skel = seq_dir / "skeleton.json"
    for name, stem, opts in (
            ("intra-only", "intra-only", {"intra_only": True}),
            ("predicted (default)", "predicted", {"skeleton": skel}),
            ("predicted, key frame", "predicted-key", {"skeleton": skel, "reference": "key"}),
            ("preset fast-decode", "fast-decode", {"skeleton": skel, "preset": "fast-decode"}),
            ("predicted, tolerance 1", "predicted-t1", {"skeleton": skel, "tolerance": 1})):
        spc = out / f"demo-{stem}.spc"
        s = pccodec.encode(clouds, spc, threads=a.threads, **opts)
        t0 = time.perf_counter()
        with pccodec.open(spc, threads=a.threads) as r:
            decoded = list(r)
        dt = time.perf_counter() - t0
        exact = all(_voxel_set(d.positions) == _voxel_set(c.positions) and
                    np.array_equal(d.colours[np.lexsort(d.positions.T[::-1])],
                                   c.colours[np.lexsort(c.positions.T[::-1])])
                    for d, c in zip(decoded, clouds))
        comp = s.component_bytes()
        gop = "".join("K" if r.frame_type == 0 else "p" for r in s.reports)
        rows.append((name, s.bytes, s.bits_per_point, 8 * comp.get("geometry", 0) / points,
                     8 * comp.get("colour", 0) / points, 8 * comp.get("motion", 0) / points,
                     len(files) / s.seconds, len(files) / dt, gop,
                     "yes" if exact else "no (lossy)"))
    print(f"\n{'mode':<24}{'bytes':>10}{'bpp':>8}{'geom':>8}{'colour':>8}{'motion':>7}"
          f"{'enc f/s':>9}{'dec f/s':>9}  {'GOPs':<14}{'lossless'}")
    for r in rows:
        print(f"{r[0]:<24}{r[1]:>10,}{r[2]:>8.3f}{r[3]:>8.3f}{r[4]:>8.3f}{r[5]:>7.3f}"
              f"{r[6]:>9.2f}{r[7]:>9.2f}  {r[8]:<14}{r[9]}")
    print("\nGOPs: K = key frame, p = predicted frame, by default predicted from the frame "
          "before it\n(the balanced preset; 'key frame': from its GOP's key frame; fast-decode: "
          "from the frame\ntwo before, docs/encoder-presets.md). A predicted frame is kept only "
          "when its\ngeometry and side information cost at most 0.98 × a key "
          "frame's (--gop-threshold).\nWith --tolerance the encoder keeps predicted voxels "
          "within T voxels of the capture and\ncodes only the rest (specks of capture noise "
          "left out).")
    print(f"\nstreams in {out}/ — try: .venv/bin/spc-info {out}/demo-predicted.spc")
    return 0


if __name__ == "__main__":
    sys.exit(main())

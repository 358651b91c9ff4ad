#!/usr/bin/env python3
"""Check pccodec.metrics against MPEG's pc_error on pairs made here, and print both side by side."""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TOOLS = Path(__file__).resolve().parent
ROOT = TOOLS.parent
for p in (str(ROOT), str(TOOLS)):
    if p not in sys.path:
        sys.path.insert(0, p)

import numpy as np  # noqa: E402

from pccodec.datasets import loot_frame  # noqa: E402
from pccodec.metrics import compute_metrics, estimate_normals  # noqa: E402
from pccodec.metrics.rdtable import json_safe  # noqa: E402
from pccodec.ply import read_ply  # noqa: E402

NAME = "check_metrics"
DEFAULT_BIN = Path(os.environ.get("PCCODEC_CACHE", Path.home() / ".cache" / "pccodec")) \
    / "pc_error" / "build" / "pc_error"
DB_TOLERANCE = 0.01
MSE_TOLERANCE = 1e-6
FIGURES = ("d1", "d2", "y", "u", "v")
# pc_error's final (symmetric) lines, by figure: (MSE label, PSNR label)
_PC_LINES = {"d1": ("mseF      (p2point)", "mseF,PSNR (p2point)"),
             "d2": ("mseF      (p2plane)", "mseF,PSNR (p2plane)"),
             "y": ("c[0],    F", "c[0],PSNRF"), "u": ("c[1],    F", "c[1],PSNRF"),
             "v": ("c[2],    F", "c[2],PSNRF"),
             "h": ("h.        (p2point)", None), "h2": ("h.        (p2plane)", None)}

DESCRIPTION = f"""\
Run spc-metrics (pccodec.metrics) and MPEG's pc_error on the same pairs and compare every figure:
D1, D2, Y, U, V (PSNR within {DB_TOLERANCE} dB, MSE within {MSE_TOLERANCE:g} relative) and the
Hausdorff value (pc_error prints the largest squared distance). The reference of each pair is a
frame with normals estimated by PCA and written into its PLY, so both tools use the same normals.
The test clouds are made here from it:
  grid F round/floor  positions snapped to a grid F times coarser (round half up, or floor)
  drop P%             P % of the points removed at random
  noise S             Gaussian noise of S voxels on the positions (float coordinates)
  noise S int         the same, rounded to integers
  colour noise S      Gaussian noise of S levels on R, G, B
  draco qp Q          a DracoPy round trip (compression level 7, quantisation Q bits)
  spc ...             our own lossy decode (pccodec.encode: voxel size, tolerance, lossy colour)
Frames: shared loot frames (--loot, unpacked into pccodec's cache folder, outside the repo) and a
generated frame (pccodec.synth through tools/make_sequence.py, in a temporary folder;
--no-synthetic to skip). Each pair runs with pc_error's defaults (--dropdups=2
--neighborsProc=1); --variants adds neighborsProc 2 and dropdups 0 and 1 on the pairs with
duplicates. pc_error is built by tools/build_pc_error.sh.
Exit status 1 if a figure is out of tolerance.
"""

EPILOG = """\
examples:
  tools/build_pc_error.sh --source /path/to/mpeg-pcc-dmetric      # once
  tools/check_metrics.py                        # loot frame 1 and a generated frame
  tools/check_metrics.py --loot 1,17 --variants --json > check.json
  tools/check_metrics.py --pairs 'grid 2 round,drop 30%' --no-synthetic
Timings are on whatever else the machine is doing: read them as rough.
"""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=NAME, description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pc-error", type=Path, default=DEFAULT_BIN, metavar="BIN",
                   help=f"pc_error binary (default {DEFAULT_BIN})")
    p.add_argument("--loot", default="1", metavar="LIST",
                   help="comma-separated loot frame numbers (default 1; '' for none)")
    p.add_argument("--no-synthetic", action="store_true", help="skip the generated frame")
    p.add_argument("--pairs", default=None, metavar="NAMES",
                   help="only these pairs (comma-separated names as in the table)")
    p.add_argument("--no-spc", action="store_true",
                   help="skip our own lossy decodes (they need an encode each)")
    p.add_argument("--variants", action="store_true",
                   help="also run neighborsProc=2 and dropdups=0/1 where the pair has duplicates")
    p.add_argument("--threads", type=int, default=2, help="pc_error's --nbThreads (default 2)")
    p.add_argument("--seed", type=int, default=1, help="random seed for drops and noise")
    p.add_argument("--json", action="store_true", help="print the rows as JSON instead")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--table", type=Path, nargs="+", metavar="JSON",
                   help="print the table of earlier --json outputs instead of running anything")
    return p


# --- clouds ------------------------------------------------------------------------------------

def write_cloud(path: Path, pos: np.ndarray, col: np.ndarray | None,
                nrm: np.ndarray | None = None) -> None:
    """Binary PLY with float32 x, y, z [nx, ny, nz] [uchar red, green, blue]."""
    dt = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if nrm is not None:
        dt += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if col is not None:
        dt += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(pos.shape[0], dtype=dt)
    for i, c in enumerate("xyz"):
        rec[c] = pos[:, i]
        if nrm is not None:
            rec["n" + c] = nrm[:, i]
    if col is not None:
        for i, c in enumerate(("red", "green", "blue")):
            rec[c] = col[:, i]
    props = "".join(f"property {'float' if t.startswith('<f') else 'uchar'} {n}\n" for n, t in dt)
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {pos.shape[0]}\n{props}"
            "end_header\n")
    with open(path, "wb") as f:
        f.write(head.encode("ascii"))
        f.write(rec.tobytes())


def test_clouds(pos: np.ndarray, col: np.ndarray, seed: int, spc: bool, workdir: Path):
    """(name, positions, colours) of every test cloud made from one reference frame."""
    rng = np.random.default_rng(seed)
    for f in (2, 3, 4):
        yield f"grid {f} round", np.floor(pos / f + 0.5) * f, col
        yield f"grid {f} floor", np.floor(pos / f) * f, col
    for pct in (10, 30, 50):
        keep = rng.random(pos.shape[0]) >= pct / 100
        yield f"drop {pct}%", pos[keep], col[keep]
    for s in (0.5, 1.0):
        noisy = pos + rng.normal(0, s, pos.shape)
        yield f"noise {s:g}", noisy, col
        yield f"noise {s:g} int", np.round(noisy), col
    for s in (3, 10):
        noisy_c = np.clip(np.round(col + rng.normal(0, s, col.shape)), 0, 255).astype(np.uint8)
        yield f"colour noise {s}", pos, noisy_c
    try:
        import DracoPy
    except ImportError:
        DracoPy = None
    if DracoPy is not None:
        for q in (8, 10):
            buf = DracoPy.encode(pos.astype(np.float32), quantization_bits=q, compression_level=7,
                                 colors=col)
            dec = DracoPy.decode(buf)
            yield f"draco qp {q}", np.asarray(dec.points, np.float64), np.asarray(dec.colors)
    if spc:
        yield from _spc_decodes(pos, col, workdir)


def _spc_decodes(pos: np.ndarray, col: np.ndarray, workdir: Path):
    """Our own lossy decodes of the frame: coarser voxels with lossy colour, and a predicted
    frame with lossy (tolerance) geometry (the frame coded after itself shifted by one voxel)."""
    import pccodec
    from pccodec.ply import PointCloud
    settings = (("spc voxel 2 qp 24", dict(voxel_size=2, colour="lossy", colour_qp=24)),
                ("spc voxel 4 qp 32", dict(voxel_size=4, colour="lossy", colour_qp=32)))
    for name, opts in settings:
        out = workdir / "spc.spc"
        pccodec.encode([PointCloud(pos, col)], out, **opts)
        frame = next(iter(pccodec.open(out)))
        yield name, np.asarray(frame.positions, np.float64), np.asarray(frame.colours)
    out = workdir / "spc_tol.spc"
    shifted = pos + np.array([1.0, 0.0, 0.0])
    pccodec.encode([PointCloud(shifted, col), PointCloud(pos, col)], out, tolerance=1.8,
                   colour="lossy", colour_qp=16, motion="none")
    frames = list(pccodec.open(out))
    yield ("spc tolerance 1.8 qp 16", np.asarray(frames[1].positions, np.float64),
           np.asarray(frames[1].colours))


# --- the two tools -----------------------------------------------------------------------------

def run_pc_error(binary: Path, a: Path, b: Path, dropdups: int, neighbors: int, threads: int
                 ) -> tuple[dict, float]:
    cmd = [str(binary), f"--fileA={a}", f"--fileB={b}", "--color=1", "--resolution=1023",
           "--hausdorff=1", f"--dropdups={dropdups}", f"--neighborsProc={neighbors}",
           f"--nbThreads={threads}"]
    t = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if res.returncode != 0 or "3. Final" not in res.stdout:
        raise RuntimeError(f"pc_error failed ({res.returncode}): {res.stdout[-400:]}"
                           f"{res.stderr[-400:]}")
    final = res.stdout.split("3. Final", 1)[1]
    out = {}
    for key, (mse_label, psnr_label) in _PC_LINES.items():
        for suffix, label in (("_mse", mse_label), ("_psnr", psnr_label)):
            if label is None:
                continue
            m = re.search(re.escape(label) + r"\s*:\s*(\S+)", final)
            out[key + suffix] = None if m is None else float(m.group(1))
    return out, wall


def run_ours(a: Path, b: Path, dropdups: int, neighbors: int) -> tuple[dict, float, float]:
    ca, cb = read_ply(a), read_ply(b)
    from plyfile import PlyData
    v = PlyData.read(str(a))["vertex"]
    normals = np.stack([v["nx"], v["ny"], v["nz"]], axis=1)
    t, c = time.perf_counter(), time.process_time()
    m = compute_metrics(ca.positions, cb.positions, colours_a=ca.colours, colours_b=cb.colours,
                        normals_a=normals, colour=True, dropdups=dropdups,
                        neighbors_proc=neighbors)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    d = m.as_dict()
    out = {f"{k}_{s}": d[f"{k}_{s}"] for k in FIGURES for s in ("mse", "psnr")}
    # pc_error's colour MSEs are on a 0..1 scale, ours on 0..255
    for k in "yuv":
        if out[f"{k}_mse"] is not None:
            out[f"{k}_mse"] /= 255.0 ** 2
    out.update(h_mse=d["hausdorff"], h2_mse=d["hausdorff_d2"], points_b=d["points_b"],
               duplicates_b=d["duplicates_b"])
    return out, wall, cpu


def compare(ours: dict, theirs: dict) -> tuple[float, float, bool]:
    """Largest PSNR difference (dB), largest relative MSE difference, and whether all agree."""
    worst_db = worst_rel = 0.0
    for key in (*FIGURES, "h", "h2"):
        x, y = ours.get(key + "_mse"), theirs.get(key + "_mse")
        if x is None or y is None:
            continue
        if key in ("h", "h2") and y < 1e-300:     # pc_error's max starts at DBL_MIN
            y = 0.0
        # pc_error prints 9 significant digits: a difference below that is no difference
        rel = 0.0 if abs(x - y) <= 5e-9 * max(abs(y), 1e-300) else abs(x - y) / max(abs(y), 1e-300)
        worst_rel = max(worst_rel, rel)
        px, py = ours.get(key + "_psnr"), theirs.get(key + "_psnr")
        if px is not None and py is not None and math.isfinite(px) and math.isfinite(py):
            worst_db = max(worst_db, abs(px - py))
    return worst_db, worst_rel, worst_db <= DB_TOLERANCE and worst_rel <= MSE_TOLERANCE


# --- main --------------------------------------------------------------------------------------

def frames(args, tmp: Path):
    for n in [int(s) for s in args.loot.split(",") if s.strip()]:
        src = loot_frame(n)        # unpacked into pccodec's cache folder, outside the repo
        if src is None:
            raise SystemExit(f"{NAME}: loot frame {n} not found (see /work/shared/data)")
        yield f"loot_{n:04d}", read_ply(src)
    if not args.no_synthetic:
        gen = tmp / "gen"
        subprocess.run([sys.executable, str(TOOLS / "make_sequence.py"), "-o", str(gen),
                        "--frames", "1", "--no-png", "--quiet"], check=True)
        yield "generated", read_ply(gen / "frame_0000.ply")


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.table:
        rows = [r for path in args.table for r in json.loads(path.read_text())["rows"]]
        print_table(rows, args.markdown)
        return 0 if all(r["ok"] for r in rows) else 1
    if not args.pc_error.exists():
        print(f"{NAME}: no pc_error at {args.pc_error}; build it with tools/build_pc_error.sh",
              file=sys.stderr)
        return 2
    wanted = None if args.pairs is None else {s.strip() for s in args.pairs.split(",")}
    rows = []
    with tempfile.TemporaryDirectory(prefix="check_metrics_") as td:
        tmp = Path(td)
        for frame, cloud in frames(args, tmp):
            pos = cloud.positions.astype(np.float64)
            col = cloud.colours
            a = tmp / f"{frame}_ref.ply"
            write_cloud(a, pos, col, estimate_normals(pos).astype(np.float32))
            for name, pb, cb in test_clouds(pos, col, args.seed, not args.no_spc, tmp):
                if wanted is not None and name not in wanted:
                    continue
                b = tmp / f"{frame}_test.ply"
                write_cloud(b, pb, cb)
                options = [(2, 1)]
                if args.variants:
                    options += [(2, 2), (0, 1), (1, 1)]
                for dropdups, neighbors in options:
                    ours, wall, cpu = run_ours(a, b, dropdups, neighbors)
                    if (dropdups, neighbors) != (2, 1) and ours["duplicates_b"] == 0:
                        continue        # the variants only differ where there are duplicates
                    theirs, pc_wall = run_pc_error(args.pc_error, a, b, dropdups, neighbors,
                                                   args.threads)
                    db, rel, ok = compare(ours, theirs)
                    row = dict(frame=frame, pair=name, dropdups=dropdups,
                               neighbors_proc=neighbors, points_b=ours["points_b"],
                               duplicates_b=ours["duplicates_b"], ours=ours, pc_error=theirs,
                               max_db=db, max_rel_mse=rel, ok=ok, ours_wall_s=wall,
                               ours_cpu_s=cpu, pc_error_wall_s=pc_wall)
                    rows.append(row)
                    if not args.quiet:
                        print(f"{frame} {name} dd={dropdups} np={neighbors}: max {db:.5f} dB, "
                              f"rel {rel:.2e} {'ok' if ok else 'MISMATCH'}", file=sys.stderr)
    if args.json:
        print(json.dumps(json_safe({"rows": rows}), indent=1))
    else:
        print_table(rows, args.markdown)
    bad = [r for r in rows if not r["ok"]]
    if bad and not args.json:
        print(f"{len(bad)} of {len(rows)} pairs out of tolerance", file=sys.stderr)
    return 1 if bad else 0


def _f(v, digits=4) -> str:
    if v is None:           # also an infinite PSNR read back from JSON
        return "-"
    return "inf" if math.isinf(v) else f"{v:.{digits}f}"


def _psnr(figures: dict, key: str) -> str:
    v = figures.get(key + "_psnr")
    if v is None and figures.get(key + "_mse") == 0:
        return "inf"                # JSON keeps no inf: a zero MSE is an infinite PSNR
    return _f(v)


def print_table(rows: list[dict], markdown: bool) -> None:
    head = ["frame", "pair", "dd/np", "D1 ours/pc_error", "D2 ours/pc_error", "Y ours/pc_error",
            "U ours/pc_error", "V ours/pc_error", "H² ours/pc_error", "max Δ dB", "max rel MSE",
            "ours s (cpu/wall)", "pc_error s"]
    lines = []
    for r in rows:
        o, p = r["ours"], r["pc_error"]
        cells = [r["frame"], r["pair"], f"{r['dropdups']}/{r['neighbors_proc']}"]
        cells += [f"{_psnr(o, k)} / {_psnr(p, k)}" for k in FIGURES]
        cells += [f"{_f(o['h_mse'], 2)} / {_f(p['h_mse'], 2)}", f"{r['max_db']:.5f}",
                  f"{r['max_rel_mse']:.1e}",
                  f"{r['ours_cpu_s']:.2f}/{r['ours_wall_s']:.2f}", f"{r['pc_error_wall_s']:.1f}"]
        lines.append(cells)
    if markdown:
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for c in lines:
            print("| " + " | ".join(c) + " |")
        return
    widths = [max(len(h), *(len(c[i]) for c in lines)) if lines else len(h)
              for i, h in enumerate(head)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    for c in lines:
        print("  ".join(x.ljust(w) for x, w in zip(c, widths)))


if __name__ == "__main__":
    sys.exit(main())

"""spc-metrics: distortion between two point clouds, computed as MPEG's pc_error does."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from ..errors import InputError, PlyError
from ..ply import read_ply
from .common import formatter, print_json, run

DESCRIPTION = """\
Compare a reference point cloud A (the original) with a test cloud B (e.g. a decoded one) exactly
as MPEG's pc_error does (same figures to its printed digits, ties between equidistant neighbours
included; checked by tools/check_metrics.py). Its defaults are ours: --dropdups=2
--neighborsProc=1 --averageNormals=1 --mseSpace=1.

  D1   point-to-point: squared distance from each point to its nearest neighbour in the other cloud
  D2   point-to-plane: that error projected on the neighbour's normal, squared, averaged over all
       equidistant nearest neighbours
  Y/U/V colour error against the mean colour of the equidistant nearest neighbours (BT.709, 0..1
       in float32 as pc_error, reported on the 0..255 scale)
  Hausdorff: pc_error's value, the largest *squared* nearest distance (and the distance itself)

Each value is computed for A→B and B→A; the final value is the worse of the two. Geometry PSNR is
10·log10(3·peak²/MSE), colour PSNR 10·log10(255²/MSE). Positions are read as float32 like
pc_error. Normals of A are read from --normals (used as given, like pc_error's --inputNorm), else
estimated by PCA over each point's 12 nearest neighbours (pc_error itself then skips D2).
Definitions: docs/metrics.md.
"""

EPILOG = """\
examples:
  spc-metrics original.ply decoded.ply
  spc-metrics original.ply decoded.ply --colour --hausdorff
  spc-metrics original.ply decoded.ply --normals original_n.ply --peak 1023 --json
  spc-metrics original.ply decoded.ply --colour --neighbors-proc 2 --dropdups 2
"""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="spc-metrics", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=formatter)
    p.add_argument("a", metavar="A.ply", help="reference cloud (the original)")
    p.add_argument("b", metavar="B.ply", help="cloud under test (e.g. the decoded one)")
    p.add_argument("--normals", metavar="A_n.ply",
                   help="PLY with the reference's normals (nx, ny, nz) at A's points, as "
                        "pc_error's --inputNorm (default: PCA over 12 nearest neighbours)")
    p.add_argument("--peak", type=float, default=1023.0,
                   help="geometry peak, pc_error's --resolution (default 1023, for 10-bit grids; "
                        "0: pc_error's own choice, the largest nearest-neighbour distance in A)")
    p.add_argument("--dropdups", type=int, choices=(0, 1, 2), default=2,
                   help="points at the same position: 0 keep all, 1 keep the first, 2 merge and "
                        "average their colours (pc_error's --dropdups; default 2)")
    p.add_argument("--neighbors-proc", "--neighborsProc", type=int, choices=(1, 2), default=1,
                   help="colour of equidistant neighbours: 1 their mean, 2 their mean weighted "
                        "by the points merged into each (pc_error's --neighborsProc; default 1)")
    p.add_argument("--colour", "--color", action="store_true",
                   help="also compute Y, U, V PSNR (both clouds need colours)")
    p.add_argument("--hausdorff", action="store_true",
                   help="also print the Hausdorff value (pc_error's: squared) and distance")
    p.add_argument("--no-d2", action="store_true",
                   help="skip point-to-plane (no normals needed; faster)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (PSNR of a zero error is null, meaning infinite)")
    return p


def read_normals(path: str, positions: np.ndarray) -> np.ndarray:
    """Normals for `positions` from a PLY with x, y, z, nx, ny, nz (matched by position)."""
    from plyfile import PlyData
    from scipy.spatial import cKDTree
    try:
        vertex = PlyData.read(path)["vertex"]
        xyz = np.stack([vertex[c] for c in ("x", "y", "z")], axis=1).astype(np.float64)
        nrm = np.stack([vertex[c] for c in ("nx", "ny", "nz")], axis=1).astype(np.float64)
    except FileNotFoundError:
        raise PlyError(f"{path}: no such file") from None
    except (KeyError, ValueError) as e:
        raise PlyError(f"{path}: needs a vertex element with x, y, z, nx, ny, nz ({e})") from None
    except Exception as e:  # plyfile raises its own types for malformed headers
        raise PlyError(f"{path}: cannot read PLY normals ({e})") from None
    if xyz.shape[0] == positions.shape[0] and np.array_equal(xyz, positions):
        return nrm
    # Another point order: match every point of A with the normals file's point at its place.
    dist, idx = cKDTree(xyz).query(positions, k=1, workers=-1)
    tol = 1e-6 * max(1.0, float(np.abs(positions).max()))
    missing = int((dist > tol).sum())
    if missing:
        raise InputError(f"{path}: {missing} points of A have no normal at their position")
    return nrm[idx]


def _fmt(v: float | None, unit: str = "dB") -> str:
    if v is None:
        return "-"
    return "inf" if math.isinf(v) else f"{v:.4f} {unit}".rstrip()


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def body(a: argparse.Namespace) -> int:
    from ..metrics import compute_metrics
    ca, cb = read_ply(a.a), read_ply(a.b)
    if a.colour:
        for name, c in ((a.a, ca), (a.b, cb)):
            if c.colours is None:
                raise InputError(f"{name}: --colour needs red/green/blue on every point")
    normals = None if a.normals is None or a.no_d2 else read_normals(a.normals, ca.positions)
    m = compute_metrics(ca.positions, cb.positions,
                        colours_a=ca.colours if a.colour else None,
                        colours_b=cb.colours if a.colour else None,
                        normals_a=normals, peak=a.peak if a.peak else None,
                        point_to_plane=not a.no_d2, colour=a.colour, dropdups=a.dropdups,
                        neighbors_proc=a.neighbors_proc)
    d = m.as_dict()
    for w in m.warnings:
        print(f"spc-metrics: warning: {w}", file=sys.stderr)
    if a.json:
        print_json(_json_safe({"a": str(Path(a.a)), "b": str(Path(a.b)), **d}))
        return 0
    dup = {0: "kept", 1: "dropped", 2: "merged"}[a.dropdups]
    print(f"A: {a.a} ({d['points_a']:,} points, {d['duplicates_a']:,} duplicates {dup})")
    print(f"B: {a.b} ({d['points_b']:,} points, {d['duplicates_b']:,} duplicates {dup})")
    print(f"peak {d['peak']:g}; normals of A: {d['normals']}; "
          f"dropdups {a.dropdups}, neighborsProc {a.neighbors_proc}")
    rows = [("D1 mse", "d1_mse", ""), ("D1 PSNR", "d1_psnr", "dB")]
    if not a.no_d2:
        rows += [("D2 mse", "d2_mse", ""), ("D2 PSNR", "d2_psnr", "dB")]
    if a.colour:
        rows += [(f"{c.upper()} PSNR", f"{c}_psnr", "dB") for c in "yuv"]
    print(f"{'':10} {'A→B':>14} {'B→A':>14} {'final':>14}")
    for label, key, unit in rows:
        vals = (d["a_to_b"][key], d["b_to_a"][key], d[key])
        print(f"{label:10} " + " ".join(f"{_fmt(v, unit):>14}" for v in vals))
    if a.hausdorff:
        print(f"Hausdorff  {d['hausdorff']:.4f} squared, as pc_error prints it "
              f"(PSNR {_fmt(d['hausdorff_psnr'])}); distance {d['hausdorff_distance']:.4f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run("spc-metrics", body, parser(), argv)


if __name__ == "__main__":
    sys.exit(main())

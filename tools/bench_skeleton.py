#!/usr/bin/env python3
"""Skeleton extraction benchmark: the STC ablation (initial / matched / adjusted) and loot checks.

Generated sequences (a directory written by tools/make_sequence.py: frame_NNNN.ply and
skeleton.json) are compared with their ground truth: mean per-joint error (cm), temporal jitter
(mean norm of the second difference, cm), left/right swaps (frames x limb pairs where the
mirrored assignment is closer to the truth), and seconds per frame. The error is also given
scaled to a 1.75 m body (the target's terms), from the sequence's standing height
(body_height_m in skeleton.json; 1.75 m when absent).

--depth-floor adds what keeping joints within 4.5 cm of the surface on a 1.75 m body (which the
loot check needs) costs against that ground truth: the truth's own joints moved by the
extractor's rule, and the least any joint kept that close could be off (a joint d deep is at
least d - 4.5 cm from any point that shallow).

The loot frames (shared data, no ground truth) are checked for what can be checked without it:
20 joints per frame, each joint's distance to the nearest point (inside the body: <= 5 cm), the
spread of bone lengths over the frames ((max - min) / median, <= 10 %).

examples:
  .venv/bin/python tools/bench_skeleton.py --seq /tmp/mh --seq /tmp/cm
  .venv/bin/python tools/bench_skeleton.py --group tuned=/tmp/a,/tmp/b --group held_out=/tmp/c
  .venv/bin/python tools/bench_skeleton.py --loot 1:31 --png /tmp/loot_png
  .venv/bin/python tools/bench_skeleton.py --units-sweep --seq /tmp/mh
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from pccodec.datasets import loot_frame  # noqa: E402
from pccodec.errors import PccodecError  # noqa: E402
from pccodec.motion.skeleton_io import read_skeleton_json  # noqa: E402
from pccodec.motion.skeleton_model import JOINT_NAMES  # noqa: E402
from pccodec.ply import read_ply  # noqa: E402
from pccodec.sequence_input import resolve_input  # noqa: E402
from pccodec.skeleton import extract_stages  # noqa: E402
from pccodec.skeleton.extract import NOMINAL_HEIGHT_M, FrameExtractor  # noqa: E402
from pccodec.skeleton.adjustment import AdjustParams, adjust  # noqa: E402
from pccodec.skeleton.initial import Params  # noqa: E402
from pccodec.skeleton import metrics  # noqa: E402

NAME = "bench_skeleton"
LOOT_UPM = 1 / 0.0018     # 8i vox10 grid: 1 voxel ≈ 1.8 mm


def _progress(quiet: bool, desc: str):
    def wrap(it):
        return tqdm(it, desc=desc, unit="frame", leave=False, disable=quiet or None)
    return wrap


def depth_floor(fx: FrameExtractor, clouds: list[np.ndarray], gt: np.ndarray,
                cm: float) -> dict:
    """Error (cm) that the depth limit alone forces against the ground truth `gt` (F×20×3);
    `fx` is the extractor that has seen `clouds`."""
    moved = metrics.joint_error(fx.keep_inside(gt), gt) * cm
    limit = fx.params.max_depth * fx.seq_norm.scale     # input units (scale: the body height)
    least = np.stack([np.maximum(metrics.distance_to_points(g, c) - limit, 0.0)
                      for g, c in zip(gt, clouds)]) * cm
    return {"rule_cm": float(moved.mean()), "least_cm": float(least.mean()),
            "rule_per_joint_cm": dict(zip(JOINT_NAMES, np.round(moved.mean(0), 2).tolist()))}


def codec_figure(files: list[Path], gt, tolerance: float = 2.0) -> dict:
    """Predicted frames' bytes (geometry only, --tolerance 2) with the true skeleton, with the
    extracted one (what spc-encode does without --skeleton) and with no skeletal motion."""
    import tempfile

    from pccodec import api
    from pccodec.bitstream import ids

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw in (("ground_truth", {"skeleton": gt}), ("extracted", {}),
                         ("no_motion", {"motion": "none"})):
            s = api.encode([str(f) for f in files], Path(tmp) / f"{name}.spc",
                           geometry_only=True, tolerance=tolerance, **kw)
            out[name] = sum(r.total_bytes for r in s.reports
                            if r.frame_type == ids.FRAME_PREDICTED)
    out["extracted_over_ground_truth"] = out["extracted"] / max(out["ground_truth"], 1)
    return out


def run_generated(path: Path, up: str | None, quiet: bool, params: Params,
                  floor: bool = False, codec: bool = False) -> dict:
    gt = read_skeleton_json(path / "skeleton.json")
    files = resolve_input(str(path))
    clouds = [read_ply(f).positions for f in files]
    if len(clouds) != len(gt):
        raise PccodecError(f"{path}: {len(clouds)} frames but {len(gt)} skeletons")
    t0, c0 = time.perf_counter(), time.process_time()
    st = extract_stages(clouds, up, params, progress=_progress(quiet, path.name))
    spf = (time.perf_counter() - t0) / len(clouds)
    cpf = (time.process_time() - c0) / len(clouds)
    cm = 100.0 / gt.units_per_metre
    height = float(gt.extra.get("body_height_m", NOMINAL_HEIGHT_M))
    rows = {}
    for stage in ("initial", "matched", "adjusted"):
        x = getattr(st, stage)
        err = metrics.joint_error(x, gt.positions) * cm
        rows[stage] = {"error_cm": float(err.mean()),
                       "error_cm_at_1_75m": float(err.mean() * NOMINAL_HEIGHT_M / height),
                       "max_joint_error_cm": float(err.mean(0).max()),
                       "jitter_cm": metrics.jitter(x) * cm,
                       "lr_swaps": metrics.lr_swaps(x, gt.positions),
                       "per_joint_cm": dict(zip(JOINT_NAMES, np.round(err.mean(0), 2).tolist()))}
    err = metrics.joint_error(st.adjusted, gt.positions).mean(axis=1) * cm * NOMINAL_HEIGHT_M \
        / height
    worst = [int(t) for t in np.argsort(-err)[:3]]
    check = {}
    check["worst_frames"] = [{"frame": t, "error_cm_at_1_75m": round(float(err[t]), 2),
                             "self_check": round(st.scores[t], 3)} for t in worst]
    check["self_check"] = [round(v, 3) for v in st.scores]
    check["up"] = [round(float(v), 4) for v in st.up]
    extra = {**check, **({"depth_floor": depth_floor(st.extractor, clouds, gt.positions, cm)}
                         if floor else {})}
    if codec:
        extra["codec"] = codec_figure(files, gt)
    return {**extra, "sequence": str(path), "frames": len(clouds), "points_per_frame":
            int(np.mean([len(c) for c in clouds])), "seconds_per_frame": spf,
            "cpu_seconds_per_frame": cpf, "body_height_m": height,
            "ground_truth_jitter_cm": metrics.jitter(gt.positions) * cm,
            "warnings": st.warnings, "stages": rows}


def run_loot(frames: list[int], quiet: bool, png: Path | None, params: Params) -> dict:
    paths = [loot_frame(i) for i in frames]
    if any(p is None for p in paths):
        raise PccodecError("loot frames not available (no shared data folder)")
    clouds, read_s = [], 0.0
    for p in tqdm(paths, desc="read", unit="frame", leave=False, disable=quiet or None):
        t = time.perf_counter()
        clouds.append(read_ply(p).positions)
        read_s += time.perf_counter() - t
    t0, c0 = time.perf_counter(), time.process_time()
    st = extract_stages(clouds, "y", params, progress=_progress(quiet, "loot"))
    spf = (time.perf_counter() - t0) / len(clouds)
    cpf = (time.process_time() - c0) / len(clouds)
    cm = 100.0 / LOOT_UPM
    out = {"frames": len(frames), "points_per_frame": int(np.mean([len(c) for c in clouds])),
           "seconds_per_frame": spf, "cpu_seconds_per_frame": cpf,
           "read_seconds_per_frame": read_s / len(clouds),
           "warnings": st.warnings, "stages": {}}
    for stage in ("initial", "matched", "adjusted"):
        x = getattr(st, stage)
        dist = np.stack([metrics.distance_to_points(x[t], clouds[t]) for t in range(len(x))]) * cm
        spread = metrics.bone_spread(x)
        out["stages"][stage] = {
            "joints_per_frame": int(x.shape[1]), "finite": bool(np.all(np.isfinite(x))),
            "max_distance_to_surface_cm": float(dist.max()),
            "joints_over_5cm": int((dist > 5).sum()),
            "max_distance_per_joint_cm": dict(zip(JOINT_NAMES, np.round(dist.max(0), 1).tolist())),
            "max_bone_spread": float(spread.max()), "median_bone_spread": float(np.median(spread)),
            "bone_spread": dict(zip(JOINT_NAMES[1:], np.round(spread, 3).tolist())),
            "jitter_cm": metrics.jitter(x) * cm}
    if png:
        from pccodec.skeleton.render import save_strip
        png.mkdir(parents=True, exist_ok=True)
        for k in range(0, len(clouds), 10):
            idx = list(range(k, min(k + 10, len(clouds))))
            save_strip(png / f"loot_{k // 10:03d}.png", [clouds[i] for i in idx],
                       st.adjusted[idx], np.array([0.0, 1.0, 0.0]),
                       [f"loot {frames[i]}" for i in idx])
        out["png"] = str(png)
    return out


def units_sweep(seed: int = 0) -> list[dict]:
    """The adjustment alone on a noisy synthetic walk, against the solver's height units."""
    from pccodec.skeleton.capsule_body import walk_pose
    rng = np.random.default_rng(seed)
    gt = np.stack([walk_pose(2 * np.pi / 33 * k, height=1.0) for k in range(60)])
    noisy = gt + rng.normal(scale=0.01, size=gt.shape)
    rows = [{"height_units": "input (no adjustment)",
             "error_cm": float(metrics.joint_error(noisy, gt).mean() * 175),
             "jitter_cm": metrics.jitter(noisy) * 175}]
    for u in (1, 10, 30, 60, 100, 175, 300, 1000):
        x = adjust(noisy, AdjustParams(height_units=u))
        rows.append({"height_units": u, "error_cm": float(metrics.joint_error(x, gt).mean() * 175),
                     "jitter_cm": metrics.jitter(x) * 175})
    return rows


def _print_generated(r: dict) -> None:
    print(f"\n{r['sequence']}: {r['frames']} frames, {r['points_per_frame']:,} points/frame, "
          f"{r['seconds_per_frame']:.3f} s/frame ({r['cpu_seconds_per_frame']:.3f} CPU s), "
          f"ground-truth jitter "
          f"{r['ground_truth_jitter_cm']:.2f} cm")
    print(f"  body height {r['body_height_m']:.3f} m; 'at 1.75 m' scales the error to a "
          f"1.75 m body")
    print(f"  {'stage':9s} {'error cm':>9s} {'at 1.75 m':>10s} {'worst joint':>12s} "
          f"{'jitter cm':>10s} {'L/R swaps':>10s}")
    for stage in ("initial", "matched", "adjusted"):
        s = r["stages"][stage]
        print(f"  {stage:9s} {s['error_cm']:9.2f} {s['error_cm_at_1_75m']:10.2f} "
              f"{s['max_joint_error_cm']:12.2f} {s['jitter_cm']:10.2f} {s['lr_swaps']:10d}")
    print("  worst frames (adjusted, at 1.75 m; self-check score): " + ", ".join(
        f"{w['frame']} {w['error_cm_at_1_75m']:.1f} cm ({w['self_check']:.2f})"
        for w in r["worst_frames"]) + f"; up found {r['up']}")
    if "codec" in r:
        c = r["codec"]
        print(f"  predicted frames, --tolerance 2, geometry: ground-truth skeleton "
              f"{c['ground_truth']:,} B, extracted {c['extracted']:,} B "
              f"(x{c['extracted_over_ground_truth']:.3f}), no motion {c['no_motion']:,} B")
    pj = r["stages"]["adjusted"]["per_joint_cm"]
    print("  adjusted per joint (cm): " + ", ".join(f"{k} {v:.1f}" for k, v in pj.items()))
    if "depth_floor" in r:
        f = r["depth_floor"]
        print(f"  depth limit's cost against the truth: {f['rule_cm']:.2f} cm with the "
              f"extractor's rule, at least {f['least_cm']:.2f} cm with any rule; by the rule: "
              + ", ".join(f"{k} {v:.1f}" for k, v in f["rule_per_joint_cm"].items() if v >= 0.05))
    for w in r["warnings"]:
        print(f"  warning: {w}")


def _print_loot(r: dict) -> None:
    print(f"\nloot: {r['frames']} frames, {r['points_per_frame']:,} points/frame, "
          f"{r['seconds_per_frame']:.3f} s/frame extraction "
          f"({r['cpu_seconds_per_frame']:.3f} CPU s; "
          f"+{r['read_seconds_per_frame']:.3f} s/frame reading the PLY)")
    print(f"  {'stage':9s} {'joints':>6s} {'max dist cm':>12s} {'>5 cm':>6s} "
          f"{'max spread':>11s} {'median spread':>14s} {'jitter cm':>10s}")
    for stage, s in r["stages"].items():
        print(f"  {stage:9s} {s['joints_per_frame']:6d} {s['max_distance_to_surface_cm']:12.2f} "
              f"{s['joints_over_5cm']:6d} {s['max_bone_spread']:11.3f} "
              f"{s['median_bone_spread']:14.3f} {s['jitter_cm']:10.2f}")
    far = {k: v for k, v in r["stages"]["adjusted"]["max_distance_per_joint_cm"].items() if v > 5}
    print("  adjusted, joints ever over 5 cm from the nearest point (max cm): "
          + (", ".join(f"{k} {v:.1f}" for k, v in far.items()) or "none"))
    worst = sorted(r["stages"]["adjusted"]["bone_spread"].items(), key=lambda kv: -kv[1])[:4]
    print("  adjusted, widest bone-length spreads (bone named by its child joint): "
          + ", ".join(f"{k} {v:.3f}" for k, v in worst))
    for w in r["warnings"]:
        print(f"  warning: {w}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=NAME, description="\n\n".join(__doc__.split("\n\n")[:4]),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[4:]))
    ap.add_argument("--seq", type=Path, action="append", default=[], metavar="DIR",
                    help="a generated sequence directory (repeatable)")
    ap.add_argument("--up", default=None, help="up axis of the generated sequences, as "
                    "spc-skeleton --up (default: found, as spc-skeleton and spc-encode do)")
    ap.add_argument("--codec", action="store_true",
                    help="also encode each generated sequence (geometry, --tolerance 2) with "
                         "its true skeleton, the extracted one and no motion: predicted "
                         "frames' bytes (slow: three encodes per sequence)")
    ap.add_argument("--group", action="append", default=[], metavar="NAME=DIR,DIR...",
                    help="also report the mean over these sequences as group NAME "
                         "(e.g. tuned=..., held_out=...); their DIRs are added to --seq")
    ap.add_argument("--loot", metavar="A:B", help="loot frames A..B-1 (1-based), e.g. 1:31")
    ap.add_argument("--png", type=Path, metavar="DIR", help="draw the loot skeletons here")
    ap.add_argument("--depth-floor", action="store_true",
                    help="also measure the error that keeping joints within 4.5 cm of the "
                         "surface forces against the ground truth (generated sequences)")
    ap.add_argument("--units-sweep", action="store_true",
                    help="also run the adjustment-units experiment (synthetic, no data needed)")
    ap.add_argument("--json", action="store_true", help="print all results as JSON")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    a = ap.parse_args(argv)
    if not a.seq and not a.group and not a.loot and not a.units_sweep:
        ap.error("give --seq DIR, --loot A:B and/or --units-sweep")
    res: dict = {"generated": [], "groups": {}, "loot": None, "units_sweep": None}
    groups = {}
    for g in a.group:
        name, _, dirs = g.partition("=")
        groups[name] = [Path(d) for d in dirs.split(",") if d]
        a.seq += [d for d in groups[name] if d not in a.seq]
    params = Params()
    try:
        for s in a.seq:
            res["generated"].append(run_generated(s, a.up, a.quiet or a.json, params,
                                                  a.depth_floor, a.codec))
            if not a.json:
                _print_generated(res["generated"][-1])
        for name, dirs in groups.items():
            rows = [r for r in res["generated"] if Path(r["sequence"]) in dirs]
            e = [r["stages"]["adjusted"]["error_cm_at_1_75m"] for r in rows]
            g = {"sequences": len(rows), "mean_error_cm_at_1_75m": float(np.mean(e)),
                 "worst_sequence_error_cm_at_1_75m": float(np.max(e)),
                 "lr_swaps": sum(r["stages"]["adjusted"]["lr_swaps"] for r in rows)}
            if all("codec" in r for r in rows):
                g["worst_extracted_over_ground_truth"] = max(
                    r["codec"]["extracted_over_ground_truth"] for r in rows)
            res["groups"][name] = g
            if not a.json:
                print(f"\ngroup {name}: {g}")
        if a.loot:
            lo, hi = (int(v) for v in a.loot.split(":"))
            res["loot"] = run_loot(list(range(lo, hi)), a.quiet or a.json, a.png, params)
            if not a.json:
                _print_loot(res["loot"])
        if a.units_sweep:
            res["units_sweep"] = units_sweep()
            if not a.json:
                print("\nadjustment alone, noisy synthetic walk (1 cm noise per coordinate):")
                for r in res["units_sweep"]:
                    print(f"  height_units {str(r['height_units']):>22s}: error "
                          f"{r['error_cm']:5.2f} cm, jitter {r['jitter_cm']:5.2f} cm")
    except PccodecError as e:
        print(f"{NAME}: error: {e}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

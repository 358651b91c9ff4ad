"""Residual study for skeleton-driven prediction (issue 5, must-show 2).

For each predicted frame: the residual |target XOR prediction| in voxels when the key frame is
used as it is (`--motion none`), deformed by the bone transforms guessed from the skeletons
(initial), after the encoder's refinement (refined), and with block motion on top (blocks:
the prediction cut into 16³ blocks, each moved by the offset within 3 voxels the encoder finds,
bitstream 1.3); "none+blocks" gives the undeformed key frame the same block search, so that the
skeleton's own share shows. Ratios: none/refined, none/blocks. Timings: the encoder's motion
estimation, the decoder's weights once per key frame and its prediction.

--block-bits also codes each predicted frame's geometry (lossless) against the refined
prediction moved by blocks of each listed size, radius and minimum gain, and sums geometry and
BLKM payload bytes per setting: what block motion costs and saves in bits, not only in voxels.

Sources:
  --sequence DIR      a sequence written by tools/make_sequence.py (frames + skeleton.json)
  --generate          write the MakeHuman + CMU 131_01 walk (30 fps, 10-bit) twice into a
                      temporary folder, with fixed sampling and with per-frame resampling
  --loot A:B          shared loot frames A..B-1, skeletons from pccodec.skeleton

Examples:
  .venv/bin/python tools/bench_residual.py --generate --frames 11 --key-interval 10
  .venv/bin/python tools/bench_residual.py --sequence out/ --reference previous --json r.json
  .venv/bin/python tools/bench_residual.py --loot 1:5
  .venv/bin/python tools/bench_residual.py --loot 1:7 --reference previous --key-interval 30 \
      --block-bits none,16:3:32,32:3:32
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pccodec.datasets import loot_frame  # noqa: E402
from pccodec.errors import PccodecError  # noqa: E402
from pccodec.geometry.octree_encoder import encode_geometry  # noqa: E402
from pccodec.motion.block_search import refine_by_blocks  # noqa: E402
from pccodec.motion.motion_estimation import (estimate_motion, quantise_skeleton,  # noqa: E402
                                              residual_count, target_codes)
from pccodec.motion.motion_syntax import write_block_motion  # noqa: E402
from pccodec.motion.predict import predict_frame  # noqa: E402
from pccodec.motion.skeleton_io import read_skeleton_json  # noqa: E402
from pccodec.motion.voxelise import voxelise  # noqa: E402
from pccodec.ply import read_ply  # noqa: E402
from pccodec.sequence_common import ReferencePredictor  # noqa: E402

NAME = "bench_residual"


def _voxels(positions: np.ndarray) -> np.ndarray:
    """Unique voxels in Morton order, as a decoder holds a decoded frame."""
    v = np.floor(np.asarray(positions) + 0.5).astype(np.int64)
    return voxelise(v, None, max(1, int(v.max()).bit_length()))[0]


def _depth_of(vox_list: list[np.ndarray], declared: int | None) -> int:
    if declared:
        return int(declared)
    top = max(int(v.max()) for v in vox_list)
    return max(1, top.bit_length())


def load_sequence(folder: Path) -> tuple[list[np.ndarray], np.ndarray, int]:
    """Frames (int voxels) and skeletons of a make_sequence folder."""
    seq = read_skeleton_json(folder / "skeleton.json")
    names = seq.extra.get("frames") or sorted(p.name for p in folder.glob("frame_*.ply"))
    frames = [_voxels(read_ply(folder / n).positions) for n in names]
    if len(frames) != len(seq):
        raise PccodecError(f"{folder}: {len(frames)} frames but {len(seq)} skeletons")
    return frames, seq.positions, _depth_of(frames, seq.extra.get("bits"))


def load_loot(spec: str, progress: bool) -> tuple[list[np.ndarray], np.ndarray, int]:
    from pccodec.skeleton.extract import extract_skeletons
    a, _, b = spec.partition(":")
    ids = list(range(int(a), int(b))) if b else [int(a)]
    paths = [loot_frame(i) for i in ids]
    if not ids or any(p is None for p in paths):
        raise PccodecError("shared loot frames not available (or empty --loot range)")
    frames = [_voxels(read_ply(p).positions) for p in paths]
    seq, _ = extract_skeletons(frames, progress=(tqdm if progress else None))
    return frames, seq.positions, 10


def generate(out: Path, frames: int, quiet: bool) -> list[tuple[str, Path]]:
    from pccodec.synth.sequence import make_sequence
    made = []
    for label, fixed in (("fixed sampling", True), ("resampled", False)):
        folder = out / label.replace(" ", "_")
        if not quiet:
            print(f"{NAME}: generating {frames} frames ({label}) in {folder}", file=sys.stderr)
        make_sequence("makehuman", out_dir=folder, frames=frames, fps=30.0, bits=10,
                      fixed_sampling=fixed, png=False)
        made.append((label, folder))
    return made


def _with_blocks(pred: np.ndarray, target: np.ndarray, depth: int) -> np.ndarray:
    return refine_by_blocks(pred, None, target, depth)[0]


def parse_block_settings(text: str) -> list[tuple[int, int, int] | None]:
    """'none,16:3:32' -> [None, (4, 3, 32)]: block edge (a power of two), radius, min gain."""
    out = []
    for item in filter(None, text.split(",")):
        if item == "none":
            out.append(None)
            continue
        edge, radius, gain = (int(x) for x in item.split(":"))
        if edge not in (4, 8, 16, 32):
            raise ValueError(f"block edge {edge}: 4, 8, 16 or 32")
        out.append((edge.bit_length() - 1, radius, gain))
    return out


def _block_bits(pred: np.ndarray, target: np.ndarray, depth: int,
                setting: tuple[int, int, int] | None) -> tuple[int, int]:
    """(geometry payload bytes, BLKM payload bytes) of target coded against pred moved by
    blocks of `setting` (None: no blocks)."""
    blkm = b""
    if setting is not None:
        log2, radius, gain = setting
        pred, _, off = refine_by_blocks(pred, None, target, depth, log2, radius, gain)
        if off.any():
            blkm = write_block_motion(off, log2, radius)
    return len(encode_geometry(target, depth, prediction=pred)[0]), len(blkm)


def _setting_name(setting: tuple[int, int, int] | None) -> str:
    return "none" if setting is None else f"{1 << setting[0]}:{setting[1]}:{setting[2]}"


def _weighted(ref: ReferencePredictor) -> tuple[ReferencePredictor, float]:
    """The reference with its skinning weights computed, and the seconds that took."""
    t0 = time.perf_counter()
    _ = ref.skin
    return ref, time.perf_counter() - t0


def study(label: str, frames: list[np.ndarray], joints: np.ndarray, depth: int,
          key_interval: int, reference: str, progress: bool,
          block_settings: list | None = None) -> dict:
    """Residuals of every predicted frame of one sequence, through the codec's own reference
    (ReferencePredictor): with --reference previous each frame is predicted from the one before
    and its skeleton, as the stream carries it (SKEL). The frames are coded losslessly, so a
    decoded frame is the frame itself."""
    rows = []
    n = len(frames)
    if n > 1:   # load the numba kernels before anything is timed
        kq = quantise_skeleton(joints[0], depth)
        estimate_motion(frames[0][:3000], kq, frames[1][:3000], joints[1], depth)
        predict_frame(frames[0][:3000], None, kq, None, depth)
    bar = tqdm(range(n), desc=label, disable=not progress, file=sys.stderr)
    ref, ref_index, key, weights_s = None, -1, -1, 0.0
    for f in bar:
        tv = frames[f]
        if f % key_interval == 0:
            ref, weights_s = _weighted(ReferencePredictor(
                tv, None, quantise_skeleton(joints[f], depth), depth))
            ref_index = key = f
            continue
        skin = ref.skin
        codes = target_codes(tv, depth)
        still = ref.predict(None)[0]
        none = residual_count(still, codes)
        none_blocks = residual_count(_with_blocks(still, tv, depth), codes)
        stats: dict = {}
        t0 = time.perf_counter()
        tq = estimate_motion(ref.voxels, ref.joints_q, tv, joints[f], depth, refine=True,
                             skin=skin, stats=stats)
        est_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        pred, _ = ref.predict(tq)
        predict_s = time.perf_counter() - t0
        refined = residual_count(pred, codes)
        blocks = residual_count(_with_blocks(pred, tv, depth), codes)
        bits = {_setting_name(b): _block_bits(pred, tv, depth, b) for b in block_settings or []}
        rows.append({"frame": f, "key": key, "reference": ref_index, "distance": f - ref_index,
                     "points": int(len(tv)),
                     "none": none, "none_blocks": none_blocks, "initial": stats["initial"],
                     "refined": refined, "blocks": blocks,
                     "ratio_initial": none / max(1, stats["initial"]),
                     "ratio_refined": none / max(1, refined),
                     "ratio_blocks": none / max(1, blocks),
                     "estimate_s": est_s, "predict_s": predict_s, "weights_s": weights_s,
                     "block_bits": bits})
        if reference == "previous":
            (ref, weights_s), ref_index = _weighted(ReferencePredictor(
                tv, None, quantise_skeleton(joints[f], depth), depth)), f
    tot = {k: int(sum(r[k] for r in rows))
           for k in ("none", "none_blocks", "initial", "refined", "blocks")}
    block_tot = {name: [sum(r["block_bits"][name][k] for r in rows) for k in (0, 1)]
                 for name in (rows[0]["block_bits"] if rows else {})}
    return {"sequence": label, "depth": depth, "frames": n, "reference": reference,
            "block_bits": block_tot,
            "key_interval": key_interval, "rows": rows, "total": tot,
            "ratio_initial": tot["none"] / max(1, tot["initial"]),
            "ratio_refined": tot["none"] / max(1, tot["refined"]),
            "ratio_blocks": tot["none"] / max(1, tot["blocks"]),
            "estimate_fps": len(rows) / max(1e-9, sum(r["estimate_s"] for r in rows))}


def _print(res: dict) -> None:
    ref = (f"key frame every {res['key_interval']}"
           + (", the frame before" if res["reference"] == "previous" else ""))
    print(f"\n{res['sequence']}: depth {res['depth']}, reference {ref}")
    print(f"{'frame':>5} {'key':>4} {'points':>7} {'none':>8} {'none+blk':>8} {'initial':>8} "
          f"{'refined':>8} {'blocks':>8} {'ratio':>6} {'ratio+b':>7} {'est s':>6} {'pred s':>6}")
    for r in res["rows"]:
        print(f"{r['frame']:5d} {r['key']:4d} {r['points']:7d} {r['none']:8d} "
              f"{r['none_blocks']:8d} {r['initial']:8d} {r['refined']:8d} {r['blocks']:8d} "
              f"{r['ratio_refined']:6.2f} {r['ratio_blocks']:7.2f} {r['estimate_s']:6.2f} "
              f"{r['predict_s']:6.3f}")
    t = res["total"]
    print(f"total: none {t['none']} (with blocks {t['none_blocks']}), initial {t['initial']} "
          f"(x{res['ratio_initial']:.2f}), refined {t['refined']} (x{res['ratio_refined']:.2f}), "
          f"with blocks {t['blocks']} (x{res['ratio_blocks']:.2f}); "
          f"estimation {res['estimate_fps']:.2f} frames/s")
    if res["block_bits"]:
        base = res["block_bits"].get("none")
        print("block edge:radius:gain   geometry B    BLKM B   total B   vs none")
        for name, (geo, blk) in res["block_bits"].items():
            vs = f"{(geo + blk) / sum(base) - 1:+8.2%}" if base else ""
            print(f"{name:>22s} {geo:12d} {blk:9d} {geo + blk:9d} {vs}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=NAME, description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequence", action="append", type=Path, default=[], metavar="DIR",
                    help="a tools/make_sequence.py output folder (repeatable)")
    ap.add_argument("--generate", action="store_true",
                    help="generate the MakeHuman + 131_01 walk, fixed and resampled")
    ap.add_argument("--frames", type=int, default=11, help="frames to generate (default 11)")
    ap.add_argument("--loot", metavar="A:B", help="shared loot frames A..B-1 (1-based)")
    ap.add_argument("--key-interval", type=int, default=10,
                    help="a key frame every N frames; the others are predicted from it "
                         "(default 10)")
    ap.add_argument("--reference", choices=("key", "previous"), default="key",
                    help="predict from the GOP's key frame, or from the frame before "
                         "(spc-encode --reference previous)")
    ap.add_argument("--block-bits", metavar="LIST", default="",
                    help="also code each predicted frame losslessly with these block settings, "
                         "comma-separated EDGE:RADIUS:MIN_GAIN or 'none' (e.g. "
                         "none,16:3:32,32:3:32), and sum geometry and BLKM bytes")
    ap.add_argument("--json", metavar="FILE", nargs="?", const="-",
                    help="write the results as JSON to FILE (or stdout)")
    ap.add_argument("--quiet", action="store_true", help="no progress bars or tables")
    args = ap.parse_args(argv)
    progress = not args.quiet and sys.stderr.isatty()
    if args.key_interval < 2:
        ap.error("--key-interval must be at least 2")
    if not (args.sequence or args.generate or args.loot):
        ap.error("give --sequence DIR, --generate or --loot A:B")
    try:
        block_settings = parse_block_settings(args.block_bits)
    except ValueError as e:
        ap.error(f"--block-bits: {e}")
    try:
        results = []
        with tempfile.TemporaryDirectory(prefix="bench_residual_") as tmp:
            sources = [(str(p), p) for p in args.sequence]
            if args.generate:
                sources += generate(Path(tmp), args.frames, args.quiet)
            for label, folder in sources:
                frames, joints, depth = load_sequence(folder)
                results.append(study(label, frames, joints, depth, args.key_interval,
                                     args.reference, progress, block_settings))
            if args.loot:
                frames, joints, depth = load_loot(args.loot, progress)
                results.append(study(f"loot {args.loot}", frames, joints, depth,
                                     args.key_interval, args.reference, progress,
                                     block_settings))
    except PccodecError as e:
        print(f"{NAME}: error: {e}", file=sys.stderr)
        return 1
    if not args.quiet and args.json != "-":
        for r in results:
            _print(r)
    if args.json:
        text = json.dumps(results, indent=1)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

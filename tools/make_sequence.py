#!/usr/bin/env python3
"""Make a ground-truth human point-cloud sequence: PLY frames, skeleton.json and a preview PNG.

Thin CLI over pccodec.synth.sequence.make_sequence; see docs/ground-truth-sequences.md.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pccodec.errors import PccodecError

NAME = "make_sequence"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=NAME,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Generate a moving person whose true skeleton is known: either the MakeHuman "
                    "body driven by a BVH motion-capture clip, or a skinned glTF character with "
                    "its own animation. Writes OUT/frame_0000.ply ... (integer voxel "
                    "coordinates on a 2^bits grid, y up, with colours), OUT/skeleton.json "
                    "(20-joint skeleton per frame, docs/skeleton-format.md) and a preview PNG.",
        epilog="examples:\n"
               "  tools/make_sequence.py --bvh assets/cmu-mocap/131_01.bvh --frames 60 -o out/\n"
               "  tools/make_sequence.py --glb assets/cesiumman/CesiumMan.glb --frames 60 -o cm/\n"
               "  tools/make_sequence.py --frames 8 --bits 9 --fixed-sampling -o small/\n"
               "  tools/make_sequence.py --frames 12 --rotate 7 --roll 180 -o turned/")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--bvh", type=Path, metavar="FILE",
                     help="BVH clip (CMU joint names) that drives the MakeHuman body "
                          "(default: assets/cmu-mocap/131_01.bvh)")
    src.add_argument("--glb", type=Path, metavar="FILE",
                     help="skinned, animated glTF binary character instead (e.g. CesiumMan)")
    ap.add_argument("-o", "--out", type=Path, required=True, metavar="DIR",
                    help="output folder (created if needed; existing frames are overwritten)")
    ap.add_argument("--frames", type=int, default=60, help="number of frames (default 60)")
    ap.add_argument("--fps", type=float, default=30.0,
                    help="output frame rate; the motion is resampled (default 30)")
    ap.add_argument("--start", type=float, default=None, metavar="SECONDS",
                    help="start time in the clip (default: for BVH the window where the body "
                         "travels furthest, for glTF 0; glTF animations loop)")
    ap.add_argument("--bits", type=int, default=10,
                    help="voxel grid of 2^bits per axis; the whole sequence is fitted into it "
                         "(default 10)")
    ap.add_argument("--density", type=float, default=3.0,
                    help="surface samples per square voxel before voxelisation; 3 gives a "
                         "closed-looking surface, 10 fills nearly every surface voxel (default 3)")
    ap.add_argument("--seed", type=int, default=0,
                    help="random seed; the same command and seed write the same bytes")
    ap.add_argument("--fixed-sampling", action="store_true",
                    help="keep one surface sampling for all frames (points move with the skin) "
                         "instead of new random samples every frame like a real capture")
    ap.add_argument("--noise", type=float, default=0.0, metavar="MM",
                    help="Gaussian position noise, standard deviation in mm (default 0)")
    ap.add_argument("--height", type=float, default=1.75, metavar="METRES",
                    help="MakeHuman body height (default 1.75; glTF characters keep their size)")
    ap.add_argument("--rotate", type=int, default=None, metavar="SEED",
                    help="turn the whole sequence by a random rotation drawn from SEED (a "
                         "capture in any orientation; skeleton.json follows)")
    ap.add_argument("--roll", type=float, default=0.0, metavar="DEGREES",
                    help="roll the body about its facing axis by 0..DEGREES over the sequence "
                         "(90: standing to lying down; 360: a cartwheel-like roll); default 0")
    ap.add_argument("--png", type=Path, default=None, metavar="PATH",
                    help="where to write the preview picture (default OUT/preview.png)")
    ap.add_argument("--no-png", action="store_true", help="do not render a preview picture")
    ap.add_argument("--check", action="store_true",
                    help="also measure each joint's distance to the nearest point (should be "
                         "under 8 cm) and the bone-length spread over time (under 1 %%)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    ap.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from tqdm import tqdm

    from pccodec.synth.sequence import make_sequence

    bar = tqdm(total=args.frames, unit="frame", desc=NAME,
               disable=args.quiet or not sys.stderr.isatty())
    try:
        res = make_sequence(
            "gltf" if args.glb else "makehuman", out_dir=args.out, bvh=args.bvh, glb=args.glb,
            frames=args.frames, fps=args.fps, start=args.start, bits=args.bits,
            density=args.density, seed=args.seed, fixed_sampling=args.fixed_sampling,
            noise_mm=args.noise, height_m=args.height,
            png=False if args.no_png else (args.png or True), rotate_seed=args.rotate,
            roll_deg=args.roll, progress=lambda _: bar.update())
    except PccodecError as e:
        bar.close()
        print(f"{NAME}: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        bar.close()
        print(f"{NAME}: error: {e}", file=sys.stderr)
        return 1
    bar.close()
    summary = {
        "frames": [str(p) for p in res.ply_paths], "skeleton": str(res.skeleton_path),
        "png": str(res.png_path) if res.png_path else None,
        "units_per_metre": res.units_per_metre, "points_per_frame": res.point_counts,
    }
    if args.check:
        from pccodec.synth.checks import bone_length_spread, joint_surface_distances_m

        dist = joint_surface_distances_m(res.ply_paths, res.skeleton_path)
        summary["max_joint_to_surface_m"] = round(float(dist.max()), 4)
        summary["max_bone_length_spread"] = float(bone_length_spread(res.skeleton_path).max())
    if args.json:
        print(json.dumps(summary))
    elif not args.quiet:
        n = res.point_counts
        print(f"wrote {len(n)} frames ({min(n)}..{max(n)} points, "
              f"{res.units_per_metre:.1f} voxels/m) and {res.skeleton_path}"
              + (f", picture {res.png_path}" if res.png_path else ""))
        if args.check:
            print(f"joints inside the body: max distance to the nearest point "
                  f"{100 * summary['max_joint_to_surface_m']:.1f} cm; bone lengths vary by at "
                  f"most {100 * summary['max_bone_length_spread']:.2g} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())

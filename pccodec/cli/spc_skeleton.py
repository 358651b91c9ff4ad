"""spc-skeleton: 20-joint skeletons for a point-cloud sequence, without markers or training."""
from __future__ import annotations

import argparse
import warnings
from pathlib import Path


from ..motion.skeleton_io import write_skeleton_json
from ..ply import read_ply
from ..sequence_input import resolve_input
from .common import Progress, formatter, print_json, run

DESCRIPTION = """\
Extract one 20-joint skeleton per frame (joint names and order as in the skeleton file format,
docs/skeleton-format.md) with the STC method: per frame a geodesic segmentation and an initial
skeleton, left/right matching between frames, then a spatial-temporal adjustment over the
whole sequence (docs/skeleton-extraction.md). The result is in the input's coordinates and
can be passed to `spc-encode --skeleton`.

INPUT is a directory of .ply files (natural sort order), a glob ('cap/*.ply', quoted), a printf
pattern ('cap/frame_%04d.ply' with --first/--count) or one .ply file.
"""

EPILOG = """\
examples:
  spc-skeleton gen/ -o skel.json
  spc-skeleton 'loot/loot_%04d.ply' --first 1 --count 30 --up y -o loot.json --png pngs/
"""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="spc-skeleton", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=formatter)
    p.add_argument("input", metavar="INPUT", help="directory, glob, printf pattern or .ply file")
    p.add_argument("-o", "--output", required=True, metavar="SKELETON.json",
                   help="skeleton file to write")
    p.add_argument("--first", type=int, help="first frame number (pattern) or position")
    p.add_argument("--count", type=int, help="number of frames")
    p.add_argument("--up", metavar="AXIS", help="the body's up axis: x, y or z, optionally "
                   "signed (-z); default: chosen among hypotheses (the principal axes of all frames, "
                   "both signs) by how well the skeletons explain the points")
    p.add_argument("--units-per-metre", type=float, metavar="U",
                   help="input units per metre, stored in the file (default: from the body's "
                        "height, assumed 1.75 m)")
    p.add_argument("--no-adjust", action="store_true",
                   help="skip the spatial-temporal adjustment (initial + matched skeletons)")
    p.add_argument("--png", metavar="DIR", help="also draw the skeletons over the points: "
                   "DIR/skeleton_strip_NNN.png, up to 10 frames per picture")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    return p


def body(a: argparse.Namespace) -> int:
    import numpy as np

    from ..skeleton import extract_skeletons
    from ..skeleton.selfcheck import POOR, UNUSABLE

    files = resolve_input(a.input, a.first, a.count)
    prog = Progress(a.quiet or a.json)
    clouds = []
    for i, f in enumerate(files):
        clouds.append(read_ply(f).positions)
        prog("read", i + 1, len(files))
    done = [0]

    def progress(it):
        for x in it:
            yield x
            done[0] += 1
            prog("skeleton", done[0], len(clouds))

    seq, warns = extract_skeletons(clouds, a.units_per_metre, a.up, adjust_stage=not a.no_adjust,
                                   progress=progress)
    seq.extra["frames"] = [f.name for f in files]
    write_skeleton_json(a.output, seq)
    pngs = []
    if a.png:
        out = Path(a.png)
        out.mkdir(parents=True, exist_ok=True)
        from ..skeleton.render import save_strip
        up = np.asarray(seq.extra["up"])
        for k in range(0, len(clouds), 10):
            path = out / f"skeleton_strip_{k // 10:03d}.png"
            idx = list(range(k, min(k + 10, len(clouds))))
            save_strip(path, [clouds[i] for i in idx], seq.positions[idx], up,
                       [files[i].name for i in idx])
            pngs.append(str(path))
    scores = seq.extra["self_check"]
    if a.json:
        print_json({"frames": len(seq), "output": a.output, "units_per_metre":
                    seq.units_per_metre, "up": seq.extra["up"], "self_check": scores,
                    "poor_frames": [i for i, v in enumerate(scores) if v < POOR],
                    "unusable_frames": [i for i, v in enumerate(scores) if v < UNUSABLE],
                    "warnings": warns, "png": pngs})
    elif not a.quiet:
        for w in warns:
            print(f"spc-skeleton: warning: {w}")
        print(f"{a.output}: {len(seq)} skeletons of 20 joints"
              + (f", drawings in {a.png}" if a.png else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return run("spc-skeleton", body, parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())

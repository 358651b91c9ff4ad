#!/usr/bin/env python3
"""Write the skeleton extractor's test set (issue 25) and print the benchmark command.

Twelve motions (eleven CMU clips or excerpts in assets/cmu-mocap/ driving the MakeHuman body,
and CesiumMan), each once as captured and once turned to a random orientation (--rotate), all
with one surface sampling per clip (--fixed-sampling). The split into a tuned group and a
held-out third was drawn before anything was measured on it (random.Random(25) over the
eight new excerpts, plus the cartwheel held out since it came in) and is fixed here: report
the groups separately and tune nothing on the held-out one.

examples:
  .venv/bin/python tools/make_skeleton_test_set.py -o /tmp/sk25
  .venv/bin/python tools/make_skeleton_test_set.py -o /tmp/sk25 --only 13_13_jump,glb_walk
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tqdm import tqdm  # noqa: E402

from pccodec.errors import PccodecError  # noqa: E402
from pccodec.synth.sequence import make_sequence  # noqa: E402

NAME = "make_skeleton_test_set"
CMU = ROOT / "assets" / "cmu-mocap"

# name: (group, make_sequence keywords); an excerpt is used whole (start 0, its own rate).
CLIPS: dict[str, tuple[str, dict]] = {
    "131_01_walk": ("tuned", {"bvh": CMU / "131_01.bvh", "frames": 12}),
    "131_02_walk": ("tuned", {"bvh": CMU / "131_02.bvh", "frames": 12}),
    "glb_walk": ("tuned", {"source": "gltf", "frames": 12, "start": 0.0}),
    "13_13_jump": ("tuned", {"bvh": CMU / "13_13_jump_excerpt.bvh", "frames": 7, "fps": 12}),
    "13_17_boxing": ("tuned", {"bvh": CMU / "13_17_boxing_excerpt.bvh", "frames": 5,
                               "fps": 12}),
    "13_24_sweep": ("tuned", {"bvh": CMU / "13_24_sweep_excerpt.bvh", "frames": 5, "fps": 12}),
    "49_03_hop": ("tuned", {"bvh": CMU / "49_03_hop_excerpt.bvh", "frames": 5, "fps": 12}),
    "49_15_pose": ("tuned", {"bvh": CMU / "49_15_pose_excerpt.bvh", "frames": 4, "fps": 24}),
    "49_06_cartwheel": ("held_out", {"bvh": CMU / "49_06_cartwheel_excerpt.bvh", "frames": 13,
                                     "fps": 12}),
    "13_06_sit": ("held_out", {"bvh": CMU / "13_06_sit_excerpt.bvh", "frames": 6, "fps": 12}),
    "05_04_dance": ("held_out", {"bvh": CMU / "05_04_dance_excerpt.bvh", "frames": 5,
                                 "fps": 12}),
    "140_07_crouch": ("held_out", {"bvh": CMU / "140_07_crouch_excerpt.bvh", "frames": 4,
                                   "fps": 12}),
}
ROTATE_SEED0 = 101      # the turned copy of the i-th clip uses seed ROTATE_SEED0 + i


def sequences() -> list[tuple[str, str, dict]]:
    """(directory name, group, make_sequence keywords) of every sequence of the set."""
    out = []
    for i, (name, (group, kw)) in enumerate(CLIPS.items()):
        kw = {"source": "makehuman", "start": 0.0 if "fps" in kw else None, **kw}
        out.append((name, group, kw))
        out.append((f"{name}_rot", group, {**kw, "rotate_seed": ROTATE_SEED0 + i}))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog=NAME, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--out", type=Path, required=True, metavar="DIR",
                    help="directory to write one sub-directory per sequence into")
    ap.add_argument("--only", default="", metavar="NAMES",
                    help="comma-separated clip names (as in the table) to write only those")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    only = {s for s in a.only.split(",") if s}
    unknown = only - set(CLIPS)
    if unknown:
        ap.error(f"unknown clip(s) {sorted(unknown)}; known: {', '.join(CLIPS)}")
    todo = [s for s in sequences() if not only or s[0].removesuffix("_rot") in only]
    groups: dict[str, list[str]] = {}
    try:
        for name, group, kw in tqdm(todo, unit="seq", desc=NAME, disable=a.quiet or None):
            make_sequence(out_dir=a.out / name, fixed_sampling=True, png=False, **kw)
            groups.setdefault(group, []).append(str(a.out / name))
    except PccodecError as e:
        print(f"{NAME}: error: {e}", file=sys.stderr)
        return 1
    print("tools/bench_skeleton.py --codec "
          + " ".join(f"--group {g}={','.join(d)}" for g, d in groups.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Rate–distortion curves and per-frame bit plots (PNG, matplotlib) from result tables."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pccodec.bdrate import envelope as best_points  # noqa: E402
from pccodec.errors import InputError, PccodecError  # noqa: E402
from pccodec.metrics.rdtable import curve, read_table, select  # noqa: E402

NAME = "rd_plot"

DESCRIPTION = """\
Draw rate–distortion curves (rate on x, a quality column on y), one line per curve, and/or a
per-frame bits chart (stacked bytes per component for each frame, key frames marked) from the
tables tools/rd_sweep.py writes (rd_table.csv, rd_frames.csv) or any CSV/JSON with the same
columns. By default curves are the rows' "curve" column (or "codec" where there is none);
--curve LABEL=SELECTION defines them explicitly (selection syntax as in tools/bd_rate.py).
"""

EPILOG = """\
examples:
  tools/rd_plot.py out/rd_table.csv --y d1_psnr -o out/rd_d1.png
  tools/rd_plot.py out/rd_table.csv ../shared/anchors/anchors.csv --y d1_psnr \\
      --curve "ours=curve=spc" --curve "Draco=codec=draco-1.5.5,setting~geometry -qp" -o d1.png
  tools/rd_plot.py --frames out/rd_frames.csv --select "setting~tolerance=1" -o out/frame_bits.png
"""

COMPONENTS = ("geometry", "colour", "motion", "other")
# Tables written before "motion" was named so call it "skeleton" (docs/results/*/rd_frames.csv).
OLD_NAMES = {"motion": "skeleton"}
LABELS = {"bpp": "bits per input point", "non_colour_bpp": "bits per input point (all but colour)",
          "d1_psnr": "D1 PSNR (dB, point-to-point)",
          "d2_psnr": "D2 PSNR (dB, point-to-plane)", "y_psnr": "Y PSNR (dB, BT.709)"}


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def default_curves(rows: list[dict]) -> list[tuple[str, str]]:
    """(label, selection) for every distinct value of the 'curve' (else 'codec') column."""
    key = "curve" if any("curve" in r for r in rows) else "codec"
    names = list(dict.fromkeys(str(r.get(key)) for r in rows if r.get(key) is not None))
    return [(n, f"{key}={n}") for n in names]


def plot_rd(rows: list[dict], curves: list[tuple[str, str]], path: str | Path, *,
            x: str = "bpp", y: str = "d1_psnr", title: str | None = None,
            log_x: bool = True, envelope: bool = False) -> int:
    """One line per curve of y against x; returns the number of curves drawn. envelope: the
    line joins each curve's best points only (bd_rate.py --envelope), the others are faint."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.6))
    drawn = 0
    for label, sel in curves:
        xs, ys, _ = curve(select(rows, sel), x, y)
        if not xs:
            continue
        if envelope:
            ex, ey = best_points(xs, ys)
            line = ax.plot(ex, ey, marker="o", label=label)[0]
            rest = [(a, b) for a, b in zip(xs, ys) if (a, b) not in set(zip(ex, ey))]
            if rest:
                ax.plot(*zip(*rest), linestyle="none", marker="o", alpha=0.3,
                        color=line.get_color())
        else:
            ax.plot(xs, ys, marker="o", label=label)
        drawn += 1
    if not drawn:
        plt.close(fig)
        raise InputError(f"no curve has points with finite {x} and {y}")
    if log_x:
        ax.set_xscale("log")
    ax.set_xlabel(LABELS.get(x, x))
    ax.set_ylabel(LABELS.get(y, y))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return drawn


def plot_frame_bits(rows: list[dict], path: str | Path, *, title: str | None = None,
                    group: str = "setting", max_groups: int = 4) -> int:
    """Stacked bits per component for each frame, one panel per operating point (those with
    predicted frames first). Key frames are outlined and marked K. Returns the panel count."""
    groups = list(dict.fromkeys(str(r.get(group)) for r in rows))
    if not groups:
        raise InputError("per-frame table has no rows")
    is_key = lambda r: str(r.get("type", "")).startswith("key")  # noqa: E731
    inter = {g for g in groups if any(not is_key(r) for r in rows if str(r.get(group)) == g)}
    groups = sorted(groups, key=lambda g: g not in inter)[:max_groups]
    plt = _pyplot()
    fig, axes = plt.subplots(len(groups), 1, figsize=(8.5, 2.4 * len(groups) + 0.7),
                             squeeze=False)
    colours = {"geometry": "tab:blue", "colour": "tab:orange", "motion": "tab:green",
               "other": "tab:gray"}
    for ax, g in zip(axes[:, 0], groups):
        part = sorted((r for r in rows if str(r.get(group)) == g), key=lambda r: r["frame"])
        frames = [int(r["frame"]) for r in part]
        keys = [is_key(r) for r in part]
        bottom = [0.0] * len(part)
        for comp in COMPONENTS:
            old = f"{OLD_NAMES.get(comp)}_bytes"
            kbits = [8.0 * float(r.get(f"{comp}_bytes") or r.get(old) or 0) / 1000.0 for r in part]
            if any(kbits):
                ax.bar(frames, kbits, bottom=bottom, color=colours[comp], label=comp, width=0.8,
                       edgecolor=["black" if k else "none" for k in keys], linewidth=1.0)
                bottom = [b + k for b, k in zip(bottom, kbits)]
        top = max(bottom) if bottom else 1.0
        for f, h, k in zip(frames, bottom, keys):
            if k:
                ax.text(f, h + 0.02 * top, "K", ha="center", va="bottom", fontsize=8,
                        fontweight="bold")
        ax.set_ylim(0, top * 1.15 if top > 0 else 1)
        ax.set_xlim(min(frames) - 0.6, max(frames) + 0.6)
        if len(frames) <= 40:
            ax.set_xticks(frames)
        ax.set_ylabel("kbit")
        ax.set_title(f"{g}: {sum(keys)} key, {len(keys) - sum(keys)} predicted", fontsize=9)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    axes[-1, 0].set_xlabel("frame (K, outlined = key frame)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return len(groups)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=NAME, description=DESCRIPTION, epilog=EPILOG,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("tables", nargs="*", metavar="TABLE", help="RD tables (CSV/JSON), pooled")
    ap.add_argument("-o", "--out", required=True, metavar="PNG", help="output image")
    ap.add_argument("--x", default="bpp", help="rate column (default bpp)")
    ap.add_argument("--y", default="d1_psnr", help="quality column (default d1_psnr)")
    ap.add_argument("--linear-x", action="store_true", help="linear rate axis (default log)")
    ap.add_argument("--curve", action="append", default=[], metavar="LABEL=SELECTION",
                    help="a curve: its legend label and the rows it is made of (repeatable)")
    ap.add_argument("--frames", metavar="FRAMES_TABLE",
                    help="draw the per-frame bits chart from this per-frame table instead")
    ap.add_argument("--select", metavar="SELECTION",
                    help="with --frames: only these rows (e.g. one codec or setting)")
    ap.add_argument("--title", help="plot title")
    ap.add_argument("--envelope", action="store_true",
                    help="join each curve's best points only; the others are drawn faint")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        if a.frames:
            rows = read_table(a.frames)
            if a.select:
                rows = select(rows, a.select)
            n = plot_frame_bits(rows, a.out, title=a.title)
            print(f"{a.out}: per-frame bits, {n} operating point(s)")
            return 0
        if not a.tables:
            raise InputError("give at least one RD table (or --frames FRAMES_TABLE)")
        rows = [r for t in a.tables for r in read_table(t)]
        curves = []
        for spec in a.curve:
            if "=" not in spec:
                raise InputError(f"--curve {spec!r}: expected LABEL=SELECTION")
            label, sel = spec.split("=", 1)
            curves.append((label, sel))
        n = plot_rd(rows, curves or default_curves(rows), a.out, x=a.x, y=a.y, title=a.title,
                    log_x=not a.linear_x, envelope=a.envelope)
        print(f"{a.out}: {n} curve(s) of {a.y} against {a.x}")
        return 0
    except PccodecError as e:
        print(f"{NAME}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

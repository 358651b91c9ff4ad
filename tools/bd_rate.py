#!/usr/bin/env python3
"""Bjøntegaard delta rate and PSNR between two RD curves picked out of CSV/JSON result tables."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pccodec.bdrate import bjontegaard, envelope  # noqa: E402
from pccodec.errors import InputError, PccodecError  # noqa: E402
from pccodec.metrics.rdtable import curve, json_safe, read_table, select  # noqa: E402

NAME = "bd_rate"

DESCRIPTION = """\
Compute the Bjøntegaard delta rate (BD-rate, %: negative = the test codec needs fewer bits for
the same quality) and delta PSNR (BD-PSNR, dB: positive = better quality at the same rate) of a
test curve against an anchor curve. Each curve is the set of table rows matching a selection:
comma-separated KEY=VALUE (equal) or KEY~TEXT (contains) conditions, or a bare codec name.
Curves are interpolated piecewise-cubically (PCHIP) over log10(rate), as in current MPEG practice,
and compared over the range where both exist; curves that do not overlap are an error.
Rows with an infinite quality (lossless points) are left out.
"""

EPILOG = """\
examples:
  # our sweep against Draco, on D1 and Y-PSNR
  tools/bd_rate.py out/rd_table.csv --anchor draco --test spc --quality d1_psnr,y_psnr
  # against the TMC13 geometry anchors of loot_0001
  tools/bd_rate.py ../shared/anchors/anchors.csv out/rd_table.csv \\
      --anchor "codec=tmc13-v23,frame=loot_0001,setting~positionQuantizationScale 0" \\
      --test "codec=spc,setting~geometry" --quality d1_psnr,d2_psnr
"""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=NAME, description=DESCRIPTION, epilog=EPILOG,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("tables", nargs="+", metavar="TABLE",
                    help="CSV or JSON result tables (rows are pooled)")
    ap.add_argument("--anchor", required=True, metavar="SELECTION", help="rows of the anchor curve")
    ap.add_argument("--test", required=True, metavar="SELECTION", help="rows of the test curve")
    ap.add_argument("--rate", default="bpp", metavar="COLUMN",
                    help="rate column (default bpp, bits per input point)")
    ap.add_argument("--quality", default="d1_psnr", metavar="COLUMNS",
                    help="comma-separated quality columns (default d1_psnr)")
    ap.add_argument("--envelope", action="store_true",
                    help="compare each curve's best points only: a point is left out when "
                         "another of its curve has at most its rate and at least its quality "
                         "(how an encoder that picks its setting per target does)")
    ap.add_argument("--json", action="store_true", help="print the results as one JSON object")
    return ap


def compare(rows: list[dict], anchor: str, test: str, rate: str, quality: str,
            best_only: bool = False) -> dict:
    """BD figures of `test` against `anchor` for one quality column, with the points used
    (best_only: each curve's envelope)."""
    ra, qa, da = curve(select(rows, anchor), rate, quality)
    rt, qt, dt = curve(select(rows, test), rate, quality)
    if best_only:
        (ra, qa), (rt, qt) = envelope(ra, qa), envelope(rt, qt)
    for name, sel, r, dropped in (("anchor", anchor, ra, da), ("test", test, rt, dt)):
        if len(r) < 2:
            codecs = sorted({str(x.get("codec")) for x in rows})
            raise InputError(f"{name} selection {sel!r} gives {len(r)} usable points for "
                             f"{rate} / {quality} ({dropped} matching rows left out): need at "
                             f"least 2. Codecs in the tables: {', '.join(codecs)}")
    res = bjontegaard(ra, qa, rt, qt)
    return {"quality": quality, "envelope": best_only, "bd_rate_percent": res.bd_rate, "bd_psnr_db": res.bd_psnr,
            "quality_range": res.quality_range, "rate_range": res.rate_range,
            "anchor_points": len(ra), "test_points": len(rt), "notes": res.notes}


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        rows = [r for t in a.tables for r in read_table(t)]
        results = [compare(rows, a.anchor, a.test, a.rate, q.strip(), a.envelope)
                   for q in a.quality.split(",") if q.strip()]
    except PccodecError as e:
        print(f"{NAME}: error: {e}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(json_safe({"anchor": a.anchor, "test": a.test, "rate": a.rate,
                                    "results": results}), indent=2))
        return 0
    print(f"test   {a.test}\nanchor {a.anchor}\nrate   {a.rate}")
    for r in results:
        print(f"{r['quality']:>10}: {format_result(r)}")
        for note in r["notes"]:
            print(f"{'':12}{note}")
    return 0


def format_result(r: dict) -> str:
    """One line: BD-rate, BD-PSNR and the quality overlap ('-' where not computable)."""
    rate = "-" if r["bd_rate_percent"] is None else f"{r['bd_rate_percent']:+.2f} %"
    psnr = "-" if r["bd_psnr_db"] is None else f"{r['bd_psnr_db']:+.3f} dB"
    span = ("" if r["quality_range"] is None
            else f", quality overlap {r['quality_range'][0]:.2f}..{r['quality_range'][1]:.2f} dB")
    return (f"BD-rate {rate:>10}   BD-PSNR {psnr:>11}   ({r['anchor_points']} anchor vs "
            f"{r['test_points']} test points{span})")


if __name__ == "__main__":
    sys.exit(main())

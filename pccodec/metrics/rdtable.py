"""Rate–distortion tables: rows of results in CSV or JSON, and picking curves out of them.

A row is a flat dict (codec, setting, bpp, d1_psnr, ...). CSV cells are read back as numbers where
they look like numbers ("inf" included) and as None where empty. JSON files hold a list of rows or
an object with a "rows" list. Tools (rd_sweep, bd_rate, rd_plot) and the shared anchors.csv all
use this shape.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Iterable

from ..errors import InputError


def _cell(v):
    if v is None or isinstance(v, (int, float)):
        return v
    s = str(v).strip()
    if s == "":
        return None
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)           # also "inf", "nan"
    except ValueError:
        return s


def read_table(path: str | Path) -> list[dict]:
    """Rows of a CSV or JSON results table."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise InputError(f"{p}: cannot read: {e.strerror}") from None
    if p.suffix.lower() == ".json":
        try:
            obj = json.loads(text)
        except ValueError as e:
            raise InputError(f"{p}: not valid JSON ({e})") from None
        rows = obj.get("rows") if isinstance(obj, dict) else obj
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise InputError(f"{p}: expected a list of row objects (or {{\"rows\": [...]}})")
        return [{k: _cell(v) for k, v in r.items()} for r in rows]
    reader = csv.DictReader(text.splitlines())
    if not reader.fieldnames:
        raise InputError(f"{p}: empty CSV (no header line)")
    return [{k: _cell(v) for k, v in r.items() if k is not None} for r in reader]


def _csv_cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.10g}"        # inf and nan print as "inf" / "nan", which read_table accepts
    return str(v)


def write_csv(path: str | Path, rows: list[dict], columns: Iterable[str] | None = None) -> None:
    """Write rows as CSV; columns default to every key, in first-seen order."""
    cols = list(columns) if columns is not None else list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([_csv_cell(r.get(c)) for c in cols])


def json_safe(obj):
    """Replace non-finite floats by None (strict JSON has no inf/NaN), recursively."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def select(rows: list[dict], spec: str) -> list[dict]:
    """Rows matching a selection: comma-separated `key=value` (equal) or `key~text` (contains)
    conditions; a bare word means `codec=word`."""
    conds = []
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        if "=" in part:
            k, v = part.split("=", 1)
            conds.append((k.strip(), "=", v.strip()))
        elif "~" in part:
            k, v = part.split("~", 1)
            conds.append((k.strip(), "~", v.strip()))
        else:
            conds.append(("codec", "=", part))
    if not conds:
        raise InputError(f"empty selection {spec!r}")

    def ok(r: dict) -> bool:
        for k, op, v in conds:
            cell = "" if r.get(k) is None else str(r.get(k))
            if (op == "=" and cell != v) or (op == "~" and v not in cell):
                return False
        return True
    return [r for r in rows if ok(r)]


def curve(rows: list[dict], rate: str, quality: str) -> tuple[list[float], list[float], int]:
    """(rates, qualities, dropped): points with a positive rate and a finite quality, by rate.

    Lossless points (quality inf) and rows without the columns are dropped and counted."""
    pts, dropped = [], 0
    for r in rows:
        x, y = r.get(rate), r.get(quality)
        if isinstance(x, (int, float)) and isinstance(y, (int, float)) and x > 0 \
                and math.isfinite(x) and math.isfinite(y):
            pts.append((float(x), float(y)))
        else:
            dropped += 1
    pts.sort()
    return [p[0] for p in pts], [p[1] for p in pts], dropped

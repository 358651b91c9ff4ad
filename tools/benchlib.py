"""Helpers shared by the tools/ benchmarks: anchors, peak-memory sampling, timing, tables."""
from __future__ import annotations

import csv
import json
import os
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pccodec.datasets import shared_dir  # noqa: E402


def parse_frames(spec: str) -> list[int]:
    """'1:4' → [1, 2, 3]; '5' → [5]; '1,3,7' → [1, 3, 7] (loot frame numbers, 1-based)."""
    if ":" in spec:
        a, b = spec.split(":")
        return list(range(int(a), int(b)))
    return [int(x) for x in spec.split(",")]


def anchors() -> list[dict]:
    sd = shared_dir()
    p = sd / "anchors" / "anchors.csv" if sd else None
    if p is None or not p.exists():
        return []
    with open(p, newline="") as f:
        return list(csv.DictReader(f))


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@contextmanager
def peak_rss():
    """Samples the process's resident memory every 2 ms; yields a dict that gets 'peak' and
    'delta' (peak minus the level at entry), in bytes."""
    out = {"start": _rss_bytes(), "peak": 0}
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            out["peak"] = max(out["peak"], _rss_bytes())
            time.sleep(0.002)

    t = threading.Thread(target=sample, daemon=True)
    t.start()
    try:
        yield out
    finally:
        stop.set()
        t.join()
        out["peak"] = max(out["peak"], _rss_bytes())
        out["delta"] = out["peak"] - out["start"]


def print_table(rows: list[dict], cols: list[tuple[str, str, str]], out=sys.stdout) -> None:
    """cols: (key, header, format)."""
    widths = [max(len(h), *(len(format(r.get(k, ""), f)) if r.get(k) is not None else 1
                            for r in rows)) for k, h, f in cols]
    print("  ".join(h.rjust(w) for (_, h, _), w in zip(cols, widths)), file=out)
    for r in rows:
        print("  ".join((format(r[k], f) if r.get(k) is not None else "-").rjust(w)
                        for (k, _, f), w in zip(cols, widths)), file=out)


def dump_json(obj, path: str | None) -> None:
    if path:
        Path(path).write_text(json.dumps(obj, indent=2, default=float) + "\n")

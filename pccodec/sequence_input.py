"""Resolving an INPUT argument to an ordered list of PLY files: a directory (natural sort), a
glob, a printf pattern (`frame_%04d.ply` with first/count), or a single file."""
from __future__ import annotations

import glob
import os
import re
from pathlib import Path

from .errors import InputError

_PRINTF = re.compile(r"%0?\d*d")


def natural_key(s: str) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]


def resolve_input(spec: str, first: int | None = None, count: int | None = None) -> list[Path]:
    """The PLY files INPUT names, in frame order. `first`/`count` select a range (for a printf
    pattern, `first` is the first number; otherwise a 0-based position in the sorted list)."""
    if count is not None and count < 0:
        raise InputError("--count must be >= 0")
    if _PRINTF.search(spec):
        start = 0 if first is None else first
        files = []
        n = start
        while count is None or len(files) < count:
            p = Path(spec % n)
            if not p.exists():
                if count is not None:
                    raise InputError(f"{p}: no such file (pattern {spec!r}, frame {n})")
                break
            files.append(p)
            n += 1
        if not files:
            raise InputError(f"no files match the pattern {spec!r} starting at {start}")
        return files
    p = Path(spec)
    if p.is_dir():
        files = sorted((q for q in p.iterdir() if q.suffix.lower() == ".ply" and q.is_file()),
                       key=lambda q: natural_key(q.name))
        if not files:
            raise InputError(f"{spec}: directory holds no .ply files")
    elif p.is_file():
        files = [p]
    elif glob.has_magic(spec):
        files = sorted((Path(q) for q in glob.glob(spec) if os.path.isfile(q)),
                       key=lambda q: natural_key(str(q)))
        if not files:
            raise InputError(f"no files match {spec!r}")
    else:
        raise InputError(f"{spec}: no such file or directory")
    start = first or 0
    sel = files[start:] if count is None else files[start:start + count]
    if not sel:
        raise InputError(f"{spec}: --first/--count select no frames ({len(files)} available)")
    return sel

"""Where the shared test data lives, and the loot frames unpacked on demand (encoder/tool side).

The shared folder is `$PCCODEC_SHARED`, else `../shared` beside the repository checkout. The loot
frames ship xz-compressed and read-only; they are unpacked once into `$PCCODEC_CACHE` (default
`~/.cache/pccodec/loot`), never beside the originals and never into the repository.
"""
from __future__ import annotations

import lzma
import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def shared_dir() -> Path | None:
    """The shared data folder, or None where this checkout has none beside it."""
    env = os.environ.get("PCCODEC_SHARED")
    cand = Path(env) if env else REPO_ROOT.parent / "shared"
    return cand if (cand / "data").is_dir() else None


def cache_dir() -> Path:
    d = Path(os.environ.get("PCCODEC_CACHE", Path.home() / ".cache" / "pccodec"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def loot_frame(i: int) -> Path | None:
    """Path of unpacked loot frame i (1..30), or None without the shared data."""
    sd = shared_dir()
    if sd is None:
        return None
    src = sd / "data" / "loot" / f"loot_{i:04d}.ply.xz"
    if not src.exists():
        return None
    dst_dir = cache_dir() / "loot"
    dst_dir.mkdir(parents=True, exist_ok=True)
    dst = dst_dir / f"loot_{i:04d}.ply"
    if not dst.exists() or dst.stat().st_mtime < src.stat().st_mtime:
        tmp = dst.with_suffix(f".tmp{os.getpid()}")
        with lzma.open(src) as fin, open(tmp, "wb") as fout:
            while chunk := fin.read(1 << 22):
                fout.write(chunk)
        os.replace(tmp, dst)
    return dst


def asset(*parts: str) -> Path | None:
    """Path of a file under shared/data/assets, or None."""
    sd = shared_dir()
    p = sd / "data" / "assets" / Path(*parts) if sd else None
    return p if p is not None and p.exists() else None

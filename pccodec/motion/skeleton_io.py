"""Skeleton files: per-frame joint positions as JSON (docs/skeleton-format.md).

Written by tools/make_sequence.py (ground truth) and spc-skeleton (extraction), read by
spc-encode --skeleton.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SkeletonFileError
from .skeleton_model import JOINT_NAMES, NUM_JOINTS, PARENTS


@dataclass
class SkeletonSequence:
    """Joint positions (frames × 20 × 3) in the PLY's coordinates."""

    positions: np.ndarray
    units_per_metre: float
    joint_names: tuple[str, ...] = JOINT_NAMES
    parents: tuple[int, ...] = PARENTS
    extra: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.positions.shape[0])


def write_skeleton_json(path: str | Path, seq: SkeletonSequence) -> None:
    """Write `seq` as JSON; extra keys (frame file names, source, ...) go alongside."""
    obj: dict[str, Any] = {
        "format": "pccodec-skeleton",
        "version": 1,
        "joint_names": list(seq.joint_names),
        "parents": list(seq.parents),
        "units_per_metre": float(seq.units_per_metre),
        "positions": np.round(np.asarray(seq.positions, dtype=np.float64), 6).tolist(),
    }
    for k, v in seq.extra.items():
        obj.setdefault(k, v)
    Path(path).write_text(json.dumps(obj, separators=(",", ":")) + "\n")


def read_skeleton_json(path: str | Path) -> SkeletonSequence:
    """Read and validate a skeleton file; SkeletonFileError says what is wrong."""
    try:
        obj = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SkeletonFileError(f"{path}: cannot read skeleton JSON: {e}") from None
    if not isinstance(obj, dict):
        raise SkeletonFileError(f"{path}: top level must be a JSON object")
    for key in ("joint_names", "parents", "units_per_metre", "positions"):
        if key not in obj:
            raise SkeletonFileError(f"{path}: missing key {key!r}")
    names = tuple(obj["joint_names"])
    if names != JOINT_NAMES:
        raise SkeletonFileError(f"{path}: joint_names must be the 20-joint standard model "
                                f"{list(JOINT_NAMES)}, found {list(names)}")
    if tuple(obj["parents"]) != PARENTS:
        raise SkeletonFileError(f"{path}: parents must be {list(PARENTS)}")
    try:
        upm = float(obj["units_per_metre"])
        pos = np.asarray(obj["positions"], dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise SkeletonFileError(f"{path}: bad number: {e}") from None
    if not np.isfinite(upm) or upm <= 0:
        raise SkeletonFileError(f"{path}: units_per_metre must be a positive number")
    if pos.ndim != 3 or pos.shape[1:] != (NUM_JOINTS, 3):
        raise SkeletonFileError(f"{path}: positions must be frames × {NUM_JOINTS} × 3, "
                                f"found shape {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise SkeletonFileError(f"{path}: positions contain NaN or infinity")
    extra = {k: v for k, v in obj.items()
             if k not in ("joint_names", "parents", "units_per_metre", "positions")}
    return SkeletonSequence(pos, upm, names, tuple(obj["parents"]), extra)

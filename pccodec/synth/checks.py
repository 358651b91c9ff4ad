"""Checks of a written ground-truth sequence: joints inside the body, rigid bones."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..motion.skeleton_io import read_skeleton_json
from ..motion.skeleton_model import bone_lengths
from ..ply import read_ply


def joint_surface_distances_m(ply_paths: list[Path], skeleton_path: Path) -> np.ndarray:
    """frames × 20: each joint's distance to the nearest point of its frame, in metres."""
    skel = read_skeleton_json(skeleton_path)
    out = [cKDTree(read_ply(p).positions).query(skel.positions[f])[0]
           for f, p in enumerate(ply_paths)]
    return np.array(out) / skel.units_per_metre


def bone_length_spread(skeleton_path: Path) -> np.ndarray:
    """Per bone (19): (longest - shortest) / mean length over the frames."""
    lengths = bone_lengths(read_skeleton_json(skeleton_path).positions)
    return np.ptp(lengths, axis=0) / lengths.mean(axis=0)

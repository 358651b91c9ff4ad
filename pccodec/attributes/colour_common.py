"""What both colour methods and both sides share (docs/colour-coding.md is the normative text):
the checks on the voxels the colours belong to, the decode (Morton) order, the grid limit.

Each method's rules have their own module: `colour_syntax` (the COLR payload header),
`predictive_common` and `neighbour_search` (method 0, lossless), `raht_common` and
`raht_mixing` (methods 1-3, lossy). Changing any rule in them changes the bitstream.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..morton import morton_codes

MAX_DEPTH = 21                    # Morton codes of a 2^21 grid fit in 63 bits
EG_PREFIX_CTX = 12                # Exp-Golomb prefix contexts per channel, both methods


def check_voxels(voxels: np.ndarray, depth: int) -> np.ndarray:
    """Validate N×3 voxel coordinates on a 2^depth grid; returns them as int64."""
    if not isinstance(depth, (int, np.integer)) or not 1 <= depth <= MAX_DEPTH:
        raise InputError(f"colour: depth must be 1..{MAX_DEPTH}, got {depth!r}")
    v = np.asarray(voxels)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"colour: voxels must be N×3, got shape {v.shape}")
    if v.shape[0] and not np.issubdtype(v.dtype, np.integer):
        raise InputError(f"colour: voxels must be integers, got {v.dtype}")
    v = v.astype(np.int64, copy=False)
    if v.size and (v.min() < 0 or v.max() >= (1 << depth)):
        raise InputError(f"colour: voxel coordinates outside the 2^{depth} grid")
    return v


def decode_order(voxels: np.ndarray, depth: int) -> tuple[np.ndarray | None, np.ndarray]:
    """(order, codes): `voxels[order]` is in Morton order (order is None when the voxels already
    are, as the geometry decoder gives them); codes are their Morton codes, sorted.

    Raises InputError on a repeated voxel: colours are coded once per occupied voxel.
    """
    codes = morton_codes(voxels)
    increasing = bool(np.all(codes[1:] > codes[:-1]))
    if increasing:
        return None, codes
    order = np.argsort(codes, kind="stable")
    codes = codes[order]
    if codes.shape[0] > 1 and np.any(codes[1:] == codes[:-1]):
        raise InputError("colour: repeated voxel (merge duplicate points before colour coding)")
    return order, codes


def in_decode_order(a: np.ndarray, order: np.ndarray | None) -> np.ndarray:
    """Rows of `a` (given in the voxels' order) in decode order."""
    return a if order is None else a[order]


def from_decode_order(a: np.ndarray, order: np.ndarray | None) -> np.ndarray:
    """Inverse of in_decode_order."""
    if order is None:
        return a
    out = np.empty_like(a)
    out[order] = a
    return out

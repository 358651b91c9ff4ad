"""Mapping input coordinates to the voxel grid (encoder side), and merging duplicates."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .bitstream.ids import MAX_GRID_BITS
from .errors import InputError

DEFAULT_BITS = 10


@njit(cache=True, nogil=True)
def _quantise_kernel(positions, origin, voxel_size):
    """floor((p - origin) / voxel_size + 0.5) per coordinate, and the least and greatest
    result, in one pass (the numpy form is the reference: tests/test_ply_input.py)."""
    n = positions.shape[0]
    q = np.empty((n, 3), np.int64)
    lo = np.int64(1) << 62
    hi = -lo
    for i in range(n):
        for a in range(3):
            v = np.int64(np.floor((positions[i, a] - origin[a]) / voxel_size + 0.5))
            q[i, a] = v
            lo = min(lo, v)
            hi = max(hi, v)
    return q, lo, hi


@njit(cache=True, nogil=True)
def _bounds_kernel(positions):
    """Per-axis minimum and maximum, and whether every coordinate is an integer, in one pass."""
    lo = positions[0].copy()
    hi = positions[0].copy()
    integer = True
    for i in range(positions.shape[0]):
        for a in range(3):
            v = positions[i, a]
            lo[a] = min(lo[a], v)
            hi[a] = max(hi[a], v)
            if integer and v != np.floor(v):
                integer = False
    return lo, hi, integer


@dataclass(frozen=True)
class Grid:
    origin: tuple[float, float, float]
    voxel_size: float
    bits: int
    reason: str                # what chose it, printed by spc-encode

    def quantise(self, positions: np.ndarray) -> np.ndarray:
        """Input positions → integer voxel coordinates (nearest voxel centre)."""
        p = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
        q, qmin, qmax = _quantise_kernel(p, np.asarray(self.origin, dtype=np.float64),
                                         float(self.voxel_size))
        if q.size and (qmin < 0 or qmax > (1 << self.bits) - 1):
            raise InputError(f"coordinates fall outside the {self.bits}-bit grid "
                             f"(voxel size {self.voxel_size:g}); use a larger --voxel-size or --bits")
        return q


def choose_grid(frames: list[np.ndarray], voxel_size: float | None = None,
                bits: int | None = None) -> Grid:
    """The grid for a whole sequence: --voxel-size S, --bits B, or the default (voxel size 1 for
    all-integer input, else a 10-bit grid fitted to the sequence's bounding box)."""
    if voxel_size is not None and bits is not None:
        raise InputError("give either --voxel-size or --bits, not both")
    nonempty = [np.ascontiguousarray(f, dtype=np.float64) for f in frames if len(f)]
    scans = [_bounds_kernel(f) for f in nonempty]
    if nonempty:
        lo = np.min([b[0] for b in scans], axis=0)
        hi = np.max([b[1] for b in scans], axis=0)
    else:
        lo = hi = np.zeros(3)
    if voxel_size is None and bits is None:
        if all(b[2] for b in scans):
            voxel_size, reason = 1.0, "input coordinates are integers: voxel size 1 (lossless)"
        else:
            bits, reason = DEFAULT_BITS, f"non-integer input: fitted to a {DEFAULT_BITS}-bit grid"
    elif voxel_size is not None:
        reason = f"voxel size {voxel_size:g}"
    else:
        reason = f"fitted to a {bits}-bit grid"
    if voxel_size is not None:
        if not (np.isfinite(voxel_size) and voxel_size > 0):
            raise InputError("--voxel-size must be a positive number")
        origin = np.floor(lo / voxel_size) * voxel_size
        extent = int(np.floor((hi - origin).max() / voxel_size + 0.5)) if nonempty else 0
        need = max(int(extent).bit_length(), 1)      # a 1-voxel sequence still gets a 2³ grid
        if need > MAX_GRID_BITS:
            raise InputError(f"the sequence spans {extent + 1} voxels of size {voxel_size:g}: more "
                             f"than the format's 2^{MAX_GRID_BITS} grid; use a larger --voxel-size")
        return Grid(tuple(float(c) for c in origin), float(voxel_size), need, reason)
    assert bits is not None
    if not 1 <= bits <= MAX_GRID_BITS:
        raise InputError(f"--bits must be 1..{MAX_GRID_BITS}")
    span = float((hi - lo).max())
    vs = span / ((1 << bits) - 1) if span > 0 else 1.0
    return Grid(tuple(float(c) for c in lo), vs, bits, reason)


def merge_duplicates(voxels: np.ndarray, colours: np.ndarray | None
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """Unique voxels; colours of points sharing a voxel are averaged (rounded half up)."""
    if len(voxels) == 0:
        return voxels.reshape(0, 3), (None if colours is None else colours.reshape(0, 3))
    # One int64 key per voxel (21 bits per axis fit): a 1-D unique is far faster than axis=0.
    key = (voxels[:, 0] << 42) | (voxels[:, 1] << 21) | voxels[:, 2]
    ukey, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    mask = (1 << 21) - 1
    uniq = np.stack([ukey >> 42, (ukey >> 21) & mask, ukey & mask], axis=1)
    if colours is None:
        return uniq, None
    if len(uniq) == len(voxels):
        out = np.empty_like(colours)
        out[inv.ravel()] = colours
        return uniq, out
    sums = np.zeros((len(uniq), 3), dtype=np.int64)
    np.add.at(sums, inv.ravel(), colours.astype(np.int64))
    return uniq, ((sums + counts[:, None] // 2) // counts[:, None]).astype(np.uint8)

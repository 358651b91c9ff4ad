"""Mapping input coordinates to the voxel grid (encoder side), and merging duplicates."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bitstream.ids import MAX_GRID_BITS
from .errors import InputError

DEFAULT_BITS = 10


@dataclass(frozen=True)
class Grid:
    origin: tuple[float, float, float]
    voxel_size: float
    bits: int
    reason: str                # what chose it, printed by spc-encode

    def quantise(self, positions: np.ndarray) -> np.ndarray:
        """Input positions → integer voxel coordinates (nearest voxel centre)."""
        q = np.floor((positions - np.asarray(self.origin)) / self.voxel_size + 0.5)
        hi = (1 << self.bits) - 1
        if q.size and (q.min() < 0 or q.max() > hi):
            raise InputError(f"coordinates fall outside the {self.bits}-bit grid "
                             f"(voxel size {self.voxel_size:g}); use a larger --voxel-size or --bits")
        return q.astype(np.int64)


def choose_grid(frames: list[np.ndarray], voxel_size: float | None = None,
                bits: int | None = None) -> Grid:
    """The grid for a whole sequence: --voxel-size S, --bits B, or the default (voxel size 1 for
    all-integer input, else a 10-bit grid fitted to the sequence's bounding box)."""
    if voxel_size is not None and bits is not None:
        raise InputError("give either --voxel-size or --bits, not both")
    nonempty = [f for f in frames if len(f)]
    if nonempty:
        lo = np.min([f.min(axis=0) for f in nonempty], axis=0)
        hi = np.max([f.max(axis=0) for f in nonempty], axis=0)
    else:
        lo = hi = np.zeros(3)
    if voxel_size is None and bits is None:
        if all(np.array_equal(f, np.round(f)) for f in nonempty):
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

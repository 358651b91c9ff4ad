"""Block motion refinement of a predicted frame (docs/motion-prediction.md §6.1): the skinned
prediction cut into cubic blocks, each moved by a small integer offset, then voxelised again.
Decoder side (numpy + numba only); the encoder's search is block_search.py.

Skinning with 19 rigid bones cannot follow skin that twists along a limb or cloth that slides;
a per-block translation, searched by the encoder like a video codec's motion vectors, can.
"""
from __future__ import annotations

import numpy as np

from ..morton import morton_codes
from .voxelise import voxelise


def block_index(voxels: np.ndarray, block_log2: int) -> tuple[int, np.ndarray]:
    """(number of blocks, block of each voxel): blocks are the distinct cells `v >> block_log2`,
    numbered in increasing Morton order of the cells."""
    if len(voxels) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    cells = morton_codes(voxels) >> (3 * block_log2)
    if np.all(cells[1:] >= cells[:-1]):
        # A predicted frame is in Morton order already, so are its cells: number them in one pass.
        idx = np.concatenate(([0], np.cumsum(cells[1:] != cells[:-1])))
        return int(idx[-1]) + 1, idx.astype(np.int64)
    uniq, idx = np.unique(cells, return_inverse=True)
    return len(uniq), idx.astype(np.int64)


def apply_block_motion(voxels: np.ndarray, colours: np.ndarray | None, offsets: np.ndarray,
                       block_log2: int, depth: int,
                       index: tuple[int, np.ndarray] | None = None,
                       ) -> tuple[np.ndarray, np.ndarray | None]:
    """Each voxel moved by its block's offset, then voxelised (§6: off-grid voxels dropped,
    Morton order, duplicates merged with their colours averaged). `index`: block_index(voxels,
    block_log2) when the caller has it already."""
    n, idx = index if index is not None else block_index(voxels, block_log2)
    if len(offsets) != n:
        raise ValueError(f"{len(offsets)} offsets for {n} blocks")
    moved = np.asarray(voxels, dtype=np.int64) + np.asarray(offsets, dtype=np.int64)[idx]
    return voxelise(moved, colours, depth)

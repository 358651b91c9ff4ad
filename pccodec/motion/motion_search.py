"""Encoder-side scoring of one bone's candidate transform with the decoder's own fixed-point
skinning, for a sub-voxel pattern search (like a video encoder's motion-vector search).

Moving bone b changes only the voxels that b weighs in; for them the blend is split into the
fixed part from the other bones and b's part, so a candidate costs one 3×3 product per voxel.
The score of a candidate is |cells it predicts| − 2 |those cells that are target voxels|, which
is what those voxels add to |target XOR prediction| (overlaps with the cells of voxels the bone
does not move are ignored; the caller checks the whole prediction before keeping a result).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .skinning_common import ROT_BITS, WEIGHT_BITS
from ..morton import spread3


@njit(cache=True, nogil=True)
def split_blend(vox, bones, weights, rot, off, b):
    """Per voxel: the blend accumulator without bone b (int64 N×3) and b's weight (int64 N)."""
    n = vox.shape[0]
    acc = np.zeros((n, 3), dtype=np.int64)
    wb = np.zeros(n, dtype=np.int64)
    for i in range(n):
        for m in range(bones.shape[1]):
            bone = bones[i, m]
            w = np.int64(weights[i, m])
            if bone == b:
                wb[i] += w
                continue
            for r in range(3):
                acc[i, r] += w * (rot[bone, r, 0] * vox[i, 0] + rot[bone, r, 1] * vox[i, 1]
                                  + rot[bone, r, 2] * vox[i, 2] + off[bone, r])
    return acc, wb


@njit(cache=True, inline="always")
def _slot(code, mask):
    # Multiplicative hash; int64 products wrap, which only spreads the bits.
    return ((code ^ (code >> 29)) * np.int64(0x9E3779B97F4A7C1)) >> 20 & mask


@njit(cache=True, nogil=True)
def cell_table(codes):
    """Open-addressing hash set of Morton codes (-1 marks an empty slot)."""
    size = 1
    while size < 2 * codes.shape[0] + 2:
        size *= 2
    table = np.full(size, -1, dtype=np.int64)
    mask = size - 1
    for c in codes:
        s = _slot(c, mask)
        while table[s] != -1 and table[s] != c:
            s = (s + 1) & mask
        table[s] = c
    return table


@njit(cache=True, nogil=True)
def bone_score(vox, acc, wb, rot_b, off_b, depth, target, seen_keys, seen_tags, tag):
    """|predicted cells| − 2 |predicted cells that are target cells| for these voxels with bone
    b's fixed-point affine (rot_b, off_b). `target` is a cell_table of the target voxels near
    them; `seen_keys`/`seen_tags` (power-of-two size ≥ 2N) mark the cells evaluation `tag` has
    produced, so `tag` must be new each call. Cells off the grid are dropped, as the decoder
    does."""
    shift = ROT_BITS + WEIGHT_BITS
    half = np.int64(1) << (shift - 1)
    lim = np.int64(1) << depth
    tmask = target.shape[0] - 1
    smask = seen_keys.shape[0] - 1
    uniq = 0
    hits = 0
    for i in range(vox.shape[0]):
        w = wb[i]
        x = vox[i, 0]
        y = vox[i, 1]
        z = vox[i, 2]
        px = (acc[i, 0] + w * (rot_b[0, 0] * x + rot_b[0, 1] * y + rot_b[0, 2] * z + off_b[0])
              + half) >> shift
        py = (acc[i, 1] + w * (rot_b[1, 0] * x + rot_b[1, 1] * y + rot_b[1, 2] * z + off_b[1])
              + half) >> shift
        pz = (acc[i, 2] + w * (rot_b[2, 0] * x + rot_b[2, 1] * y + rot_b[2, 2] * z + off_b[2])
              + half) >> shift
        if not (0 <= px < lim and 0 <= py < lim and 0 <= pz < lim):
            continue
        code = (spread3(px) << 2) | (spread3(py) << 1) | spread3(pz)
        s = _slot(code, smask)
        while seen_tags[s] == tag and seen_keys[s] != code:
            s = (s + 1) & smask
        if seen_tags[s] == tag:
            continue
        seen_tags[s] = tag
        seen_keys[s] = code
        uniq += 1
        t = _slot(code, tmask)
        while target[t] != -1:
            if target[t] == code:
                hits += 1
                break
            t = (t + 1) & tmask
    return uniq - 2 * hits

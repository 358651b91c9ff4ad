"""Encoder of the level-sliced octree (docs/fast-profile.md §2)."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy import rangecoder as rc
from ..errors import InputError
from ..morton import morton_codes
from .fast_common import (N_GEOM_CONTEXTS, POPCOUNT, bit_context, level_class, next_level,
                          octree_levels)
from .fast_decoder import prediction_tree


@njit(cache=True, nogil=True)
def record_level(occ, nb, pidx, pocc, lvc, model, probs, bits):
    """Model the bits of one level's bytes (the decoder's order and contexts); returns the
    number of places used in probs/bits."""
    t = 0
    for j in range(occ.shape[0]):
        pj = pidx[j]
        po = np.int64(pocc[pj]) if pj >= 0 else np.int64(0)
        o = np.int64(occ[j])
        o8 = 0
        for c in range(8):
            if c == 7 and o8 == 0:
                break
            p = 0
            if pj >= 0:
                p = 1 + ((po >> c) & 1)
            bit = (o >> c) & 1
            t = rc.record_bit(probs, bits, t, model, bit_context(c, o8, occ, nb, j, lvc, p), bit)
            o8 |= bit << c
    return t


def _code_run(probs: np.ndarray, bits: np.ndarray, t: int) -> bytes:
    size = t // 4 + 64
    while True:
        st = rc.new_encoder_state()
        buf = np.zeros(size, dtype=np.uint8)
        rc.enc_run(st, buf, probs, bits, t)
        n = rc.enc_finish(st, buf)
        if n <= size:
            return buf[:n].tobytes()
        size = n + 64


def encode_fast_geometry(voxels: np.ndarray, depth: int, prediction: np.ndarray | None = None
                         ) -> tuple[bytes, np.ndarray]:
    """Code unique voxels (N×3 in [0, 2^depth)) losslessly; returns (payload, order) with
    voxels[order] what the decoder returns (Morton order)."""
    v = np.ascontiguousarray(voxels, dtype=np.int64).reshape(-1, 3)
    if v.shape[0] and (v.min() < 0 or v.max() >= 1 << depth):
        raise InputError(f"voxels must lie in [0, 2^{depth})")
    codes = morton_codes(v)
    order = np.argsort(codes, kind="stable").astype(np.int64)
    codes = codes[order]
    if codes.shape[0] > 1 and np.any(codes[1:] == codes[:-1]):
        raise InputError("voxels must be unique (merge duplicate points first)")
    if codes.shape[0] == 0 or depth == 0:
        return b"", order
    occ_all, _, start = octree_levels(codes, depth)
    pocc, pfirst, pstart, has_pred = prediction_tree(prediction, depth)
    model = rc.new_model(N_GEOM_CONTEXTS)
    lv_codes = np.zeros(1, dtype=np.int64)
    nb = np.full((1, 6), -1, dtype=np.int32)
    pidx = np.full(1, 0 if has_pred else -1, dtype=np.int32)
    sizes, parts = [], []
    for d in range(depth):
        occ = occ_all[start[d]:start[d + 1]]
        pl = pocc[pstart[d]:pstart[d + 1]] if has_pred else np.zeros(0, np.uint8)
        pf = pfirst[pstart[d]:pstart[d + 1]] if has_pred else np.zeros(0, np.int32)
        n_bits = 8 * occ.shape[0]
        probs = np.empty(n_bits, dtype=np.uint16)
        bits = np.empty(n_bits, dtype=np.uint8)
        t = record_level(occ, nb, pidx, pl, level_class(d, depth), model, probs, bits)
        part = _code_run(probs, bits, t)
        sizes.append(len(part))
        parts.append(part)
        total = int(POPCOUNT[occ].sum())
        lv_codes, nb, pidx = next_level(lv_codes, occ, nb, pidx, pl, pf, total, d + 1 < depth)
    return np.array(sizes, dtype="<u4").tobytes() + b"".join(parts), order

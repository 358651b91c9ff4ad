"""Decoder of the level-sliced octree (docs/fast-profile.md §2), the fast profile's geometry.

One adaptive context per bit, contexts from face-neighbour and prediction indices carried from
a level to the next (fast_common), one range-coder stream per level so that a depth-D decode
reads levels 0 .. D-1 only. Imports nothing from the encoder side.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy import rangecoder as rc
from ..entropy.model_common import OVERRUN_SLACK
from ..errors import CorruptStreamError
from ..morton import morton_codes, morton_voxels
from .fast_common import (LEVEL_SIZE_BYTES, N_GEOM_CONTEXTS, POPCOUNT, bit_context, level_class,
                          next_level, octree_levels)
from .octree_common import check_geometry_size

_E_TOO_MANY = 1
_E_OVERRUN = 2


@njit(cache=True, nogil=True)
def decode_levels_kernel(data, starts, ends, lvcs, stop, n_max, pocc, pfirst, pstart, has_pred,
                         model):
    """Decode levels 0 .. stop-1; returns (Morton codes of level `stop`, error, level)."""
    codes = np.zeros(1, dtype=np.int64)
    nb = np.full((1, 6), -1, dtype=np.int32)
    pidx = np.full(1, 0 if has_pred else -1, dtype=np.int32)
    empty8 = np.zeros(0, dtype=np.uint8)
    empty32 = np.zeros(0, dtype=np.int32)
    for d in range(stop):
        n = codes.shape[0]
        occ = np.zeros(n, dtype=np.uint8)
        st = rc.dec_init(data, starts[d], ends[d])
        code, rng, pos, end, over = rc.dec_state_load(st)
        lvc = lvcs[d]
        pl = pocc[pstart[d]:pstart[d + 1]] if has_pred else empty8
        pf = pfirst[pstart[d]:pstart[d + 1]] if has_pred else empty32
        total = 0
        for j in range(n):
            pj = pidx[j]
            po = np.int64(pl[pj]) if pj >= 0 else np.int64(0)
            o8 = 0
            for c in range(8):
                if c == 7 and o8 == 0:
                    o8 = 128                            # an occupied node has a child
                    break
                p = 0
                if pj >= 0:
                    p = 1 + ((po >> c) & 1)
                ctx = bit_context(c, o8, occ, nb, j, lvc, p)
                bit, code, rng, pos, over = rc.dec_bit_ctx_local(data, code, rng, pos, end,
                                                                 over, model, ctx)
                o8 |= bit << c
            occ[j] = o8
            total += POPCOUNT[o8]
            if total > n_max:
                return codes, _E_TOO_MANY, d
        if over > OVERRUN_SLACK:
            return codes, _E_OVERRUN, d
        codes, nb, pidx = next_level(codes, occ, nb, pidx, pl, pf, total, d + 1 < stop)
    return codes, 0, stop


def prediction_tree(prediction: np.ndarray | None, depth: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """(occ, first, start, non-empty) of the prediction's octree (§2)."""
    if prediction is None or len(prediction) == 0:
        return (np.zeros(0, np.uint8), np.zeros(0, np.int32), np.zeros(depth + 1, np.int64),
                False)
    codes = morton_codes(np.asarray(prediction))
    if codes.shape[0] > 1 and not np.all(codes[1:] > codes[:-1]):   # normally Morton order
        codes = np.sort(codes)
        codes = codes[np.concatenate(([True], codes[1:] != codes[:-1]))]
    occ, first, start = octree_levels(codes, depth)
    return occ, first, start, True


def split_levels(payload: bytes, depth: int, stop: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The payload as bytes and each level's (start, end) (§2: size table, then levels)."""
    data = np.frombuffer(bytes(payload), dtype=np.uint8)
    table = LEVEL_SIZE_BYTES * depth
    if data.shape[0] < table:
        raise CorruptStreamError(f"geometry payload of {data.shape[0]} bytes is shorter than "
                                 f"its {table}-byte level table", offset=0)
    sizes = np.frombuffer(data[:table].tobytes(), dtype="<u4").astype(np.int64)
    ends = table + np.cumsum(sizes)
    if depth and ends[-1] != data.shape[0]:
        raise CorruptStreamError(f"geometry level sizes add up to {int(ends[-1])} bytes, the "
                                 f"payload has {data.shape[0]}", offset=0)
    starts = ends - sizes
    return data, starts[:max(stop, 1)], ends[:max(stop, 1)]


def decode_fast_geometry(payload: bytes, depth: int, num_points: int,
                         prediction: np.ndarray | None = None,
                         max_depth: int | None = None) -> np.ndarray:
    """M×3 int64 voxels in Morton order. `max_depth` D < depth: the nodes of level D on the
    2^D grid, reading levels 0 .. D-1 only. `prediction`: the predicted voxels (predicted
    frames), as the encoder was given."""
    stop = check_geometry_size(depth, num_points, max_depth)
    if num_points == 0 or depth == 0:
        if len(payload):
            raise CorruptStreamError("geometry payload of an empty frame or a 0-bit grid must "
                                     "be empty", offset=0)
        return np.zeros((num_points, 3), dtype=np.int64)
    data, starts, ends = split_levels(payload, depth, stop)
    if stop == 0:
        return np.zeros((1, 3), dtype=np.int64)
    pocc, pfirst, pstart, has_pred = prediction_tree(prediction, depth)
    lvcs = np.array([level_class(d, depth) for d in range(depth)], dtype=np.int64)
    codes, err, level = decode_levels_kernel(data, starts, ends, lvcs, stop, num_points, pocc,
                                             pfirst, pstart, has_pred,
                                             rc.new_model(N_GEOM_CONTEXTS))
    if err == _E_TOO_MANY:
        raise CorruptStreamError(f"geometry level {level + 1} holds more nodes than the "
                                 f"{num_points} points announced")
    if err == _E_OVERRUN:
        raise CorruptStreamError(f"geometry level {level} data ends early",
                                 offset=int(ends[level]))
    if stop == depth and codes.shape[0] != num_points:
        raise CorruptStreamError(f"geometry decodes {codes.shape[0]} points, the frame "
                                 f"announces {num_points}")
    return morton_voxels(codes)

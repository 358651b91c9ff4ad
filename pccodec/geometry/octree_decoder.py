"""Octree geometry decoder (docs/geometry-coding.md). Imports nothing from the encoder side.

Limits: depth in [0, MAX_DEPTH = 24]; num_points <= MAX_POINTS = 2^26. No level may hold more
nodes than num_points, the range decoder may not read more than OVERRUN_SLACK bytes past the
payload, and the last level must hold exactly num_points voxels; otherwise CorruptStreamError.
Memory: ~62 MiB of model tables plus ~140 bytes per node of the widest level decoded, so a
caller that accepts num_points from a stream should cap it at what it is prepared to allocate.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy import rangecoder as rc
from ..entropy.mixer import apm_update
from ..entropy.model_common import OVERRUN_SLACK
from ..errors import CorruptStreamError
from ..intrinsics import prefetch
from .octree_common import (CONTRIB, FLAGS_KNOWN, FLAG_FRESH, FLAG_PREDICTED, N_INPUTS_INTRA,
                            check_geometry_size, N_INPUTS_PRED, N_MIX_INPUTS, OWN,
                            ROOT_NEIGHBOURS, GeometryState, apm_context, child_contexts,
                            child_voxels, expand_level, learn, node_window, node_window_split,
                            popcount64, pred_windows, predict, prediction_levels, refine,
                            sibling_contexts)

_E_TOO_MANY = -1
_E_OVERRUN = -2


@njit(cache=True, inline="always")
def _prefetch_rows(model, apm, ctx, n_in):
    for m in range(n_in):
        prefetch(model, ctx[m])
    prefetch(apm, apm_context(ctx))


@njit(cache=True, inline="always")
def _decode_level(st, data, model, weights, apm, nx, ny, nz, nbr, band, use_pred, px, py, pz, pocc,
                  limit):
    """Decode the occupancy bytes of one level's nodes. Returns (occ, children) or, on a
    hostile stream, (occ, _E_TOO_MANY / _E_OVERRUN), stopping at once.

    The model tables are far bigger than the caches, so before each bit is decoded the contexts
    of the next one are formed for both values of this bit and their rows prefetched: the next
    child's given this sibling empty or occupied, or, at child 7, the next node's first child
    given child 7 empty or occupied. The matching set is then used as is. This changes no
    result, only when memory is read."""
    n = nbr.shape[0]
    occ = np.zeros(n, np.uint8)
    if n == 0:
        return occ, 0
    cb = np.zeros((3, N_INPUTS_PRED), np.int64)    # current contexts and the two candidates
    s = np.zeros(N_MIX_INPUTS, np.int64)
    n_in = N_INPUTS_PRED if use_pred else N_INPUTS_INTRA
    children = 0
    pm = np.uint64(0)
    pm_next = np.uint64(0)
    pms = pred_windows(px, py, pz, pocc, nx, ny, nz) if use_pred else np.zeros(0, np.uint64)
    if use_pred:
        pm = pms[0]
    k1, u, n27 = node_window(nbr, occ, 0)
    cur = 0
    sel = child_contexts(k1, u, n27, 0, pm, 0, band, use_pred, cb[0])
    k1_next0 = k1_next1 = u_next = n27_next = np.uint64(0)
    code, rng, pos, end, over = rc.dec_state_load(st)     # in registers for the whole level
    for j in range(n):
        o8 = 0
        for i in range(8):
            a0 = (cur + 1) % 3
            a1 = (cur + 2) % 3
            sel0 = sel1 = 0
            if i < 7:
                sel0, sel1 = sibling_contexts(k1, u & ~OWN[i], n27, o8, pm, i + 1, band,
                                              use_pred, cb[a0], cb[a1])
                _prefetch_rows(model, apm, cb[a0], n_in)
                _prefetch_rows(model, apm, cb[a1], n_in)
            elif j + 1 < n:
                k1n, u_next, n27_next, op = node_window_split(nbr, occ, j + 1, j)
                k1_next0 = k1_next1 = k1n
                if op >= 0:
                    k1_next0 |= CONTRIB[op, o8]
                    k1_next1 |= CONTRIB[op, o8 | 128]
                if use_pred:
                    pm_next = pms[j + 1]
                sel0 = child_contexts(k1_next0, u_next, n27_next, 0, pm_next, 0, band, use_pred,
                                      cb[a0])
                sel1 = child_contexts(k1_next1, u_next, n27_next, 0, pm_next, 0, band, use_pred,
                                      cb[a1])
                if o8 != 0:
                    _prefetch_rows(model, apm, cb[a0], n_in)
                _prefetch_rows(model, apm, cb[a1], n_in)
            if i == 7 and o8 == 0:
                bit = 1                       # a node has at least one child: inferred
            else:
                ctx = cb[cur]
                p12, selw = predict(model, weights, ctx, sel, s, n_in)
                actx = apm_context(ctx)
                p16, knot = refine(apm, actx, p12)
                bit, code, rng, pos, over = rc.dec_bit_local(data, code, rng, pos, end, over,
                                                             p16)
                apm_update(apm, actx, knot, bit)
                learn(model, weights, ctx, selw, s, n_in, p12, bit)
            if bit:
                o8 |= 1 << i
                k1 |= OWN[i]
                cur = a1
                sel = sel1
            else:
                cur = a0
                sel = sel0
            u &= ~OWN[i]
        occ[j] = o8
        children += popcount64(np.uint64(o8))
        if children > limit or over > OVERRUN_SLACK:
            rc.dec_state_store(st, code, rng, pos, over)
            return occ, _E_TOO_MANY if children > limit else _E_OVERRUN
        k1 = k1_next1 if o8 & 128 else k1_next0
        u = u_next
        n27 = n27_next
        pm = pm_next
    rc.dec_state_store(st, code, rng, pos, over)
    return occ, children


# Both modes go through wrappers that inline _decode_level with use_pred constant (faster, and
# numba 0.68 miscompiled the predicted variant with a runtime use_pred once model E was
# added; the reference tests catch such breakage: see docs/geometry-coding.md).
@njit(cache=True, nogil=True)
def _decode_level_intra(st, data, model, weights, apm, nbr, band, limit):
    e = np.zeros(0, np.int64)
    return _decode_level(st, data, model, weights, apm, e, e, e, nbr, band, False, e, e, e,
                         np.zeros(0, np.uint8), limit)


@njit(cache=True, nogil=True)
def _decode_level_pred(st, data, model, weights, apm, nx, ny, nz, nbr, band, px, py, pz, pocc,
                       limit):
    return _decode_level(st, data, model, weights, apm, nx, ny, nz, nbr, band, True, px, py, pz,
                         pocc, limit)


def decode_geometry(payload: bytes, depth: int, num_points: int, max_depth: int | None = None,
                    prediction: np.ndarray | None = None,
                    state: GeometryState | None = None) -> np.ndarray:
    """Decode a geometry payload: M x 3 int64 voxels in Morton order (x most significant).

    With `max_depth` = D < depth, decoding stops after level D and returns that level's nodes
    on the 2^D grid (a level-of-detail preview). `prediction` must be the same voxel set the
    encoder was given (or None for both). `state`: where the coder starts (fresh when None),
    as the encoder's did; it is left as the payload ends (TOOL_CONTEXT_CARRY).
    """
    stop = check_geometry_size(depth, num_points, max_depth)
    data = np.frombuffer(bytes(payload), dtype=np.uint8)
    if data.shape[0] < 1:
        raise CorruptStreamError("geometry payload is empty (no header byte)", offset=0)
    flags = int(data[0])
    if flags & ~FLAGS_KNOWN:
        raise CorruptStreamError(f"geometry header has reserved bits set (0x{flags:02x})",
                                 offset=0)
    if flags & FLAG_FRESH:
        if state is None:
            raise CorruptStreamError("geometry header asks for a fresh coder state, but the "
                                     "stream carries none (TOOL_CONTEXT_CARRY)", offset=0)
        state.reset()
    use_pred = bool(flags & FLAG_PREDICTED)
    if use_pred != (prediction is not None):
        raise CorruptStreamError("geometry payload was coded %s a prediction but the decoder "
                                 "was called %s one" % (("with", "without") if use_pred
                                                        else ("without", "with")), offset=0)
    if num_points == 0:
        return np.zeros((0, 3), dtype=np.int64)
    nx = ny = nz = np.zeros(1, dtype=np.int64)
    nbr = ROOT_NEIGHBOURS
    if stop == 0:
        return np.zeros((1, 3), dtype=np.int64)
    plev = prediction_levels(prediction, depth) if use_pred else None
    st = rc.dec_init(data, 1, data.shape[0])
    gs = GeometryState() if state is None else state
    model, weights, apm = gs.model, gs.weights, gs.apm
    for level in range(stop):
        band = min(depth - 1 - level, 2)
        if plev is None:
            occ, count = _decode_level_intra(st, data, model, weights, apm, nbr, band,
                                             num_points)
        else:
            occ, count = _decode_level_pred(st, data, model, weights, apm, nx, ny, nz, nbr,
                                            band, *plev[level], num_points)
        if count == _E_TOO_MANY:
            raise CorruptStreamError(f"geometry level {level + 1} holds more nodes than the "
                                     f"{num_points} points announced")
        if count == _E_OVERRUN or st[4] > OVERRUN_SLACK:
            raise CorruptStreamError(f"geometry payload ends early (at level {level + 1})",
                                     offset=data.shape[0])
        if level + 1 < stop:
            nx, ny, nz, nbr = expand_level(nx, ny, nz, nbr, occ)
    voxels = child_voxels(nx, ny, nz, occ)
    if stop == depth and voxels.shape[0] != num_points:
        raise CorruptStreamError(f"geometry decodes to {voxels.shape[0]} points, not the "
                                 f"{num_points} announced")
    return voxels

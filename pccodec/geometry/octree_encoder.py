"""Octree geometry encoder (docs/geometry-coding.md): the mirror of octree_decoder.py."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy import rangecoder as rc
from ..entropy.mixer import apm_update
from ..errors import InputError
from ..intrinsics import prefetch
from .octree_common import (FLAG_FRESH, FLAG_PREDICTED, MAX_DEPTH, MAX_POINTS,
                            N_INPUTS_INTRA, N_INPUTS_PRED, N_MIX_INPUTS, OWN, GeometryState,
                            ROOT_NEIGHBOURS, apm_context, build_levels, child_contexts,
                            expand_level, learn, morton_order, node_window, pred_windows,
                            predict, prediction_levels, refine)


LOOKAHEAD = 8                   # bits whose model rows are being fetched ahead of coding


@njit(cache=True, inline="always")
def _encode_level(probs, bits, t, model, weights, apm, nx, ny, nz, nbr, occ, band, use_pred,
                  px, py, pz, pocc):
    """Model the occupancy bytes `occ` of one level's nodes (the mirror of _decode_level):
    append each coded bit and its probability to bits / probs from index t; returns the new t.
    The range coder runs afterwards over the whole payload (rc.enc_run).

    Every bit is known here, so the contexts are formed LOOKAHEAD bits ahead of their use, into
    a ring, and their model rows prefetched: the loop then rarely waits for memory."""
    n = occ.shape[0]
    pms = pred_windows(px, py, pz, pocc, nx, ny, nz) if use_pred else np.zeros(0, np.uint64)
    ring = np.zeros((LOOKAHEAD, N_INPUTS_PRED), np.int64)
    ring_sel = np.zeros(LOOKAHEAD, np.int64)
    ring_bit = np.zeros(LOOKAHEAD, np.int64)
    s = np.zeros(N_MIX_INPUTS, np.int64)
    n_in = N_INPUTS_PRED if use_pred else N_INPUTS_INTRA
    pm = np.uint64(0)
    k1 = u = n27 = np.uint64(0)
    j = 0                          # the producer's node and child
    i = 0
    produced = 0
    consumed = 0
    while True:
        while j < n and produced - consumed < LOOKAHEAD:
            if i == 0:
                k1, u, n27 = node_window(nbr, occ, j)
                if use_pred:
                    pm = pms[j]
            o8 = np.int64(occ[j])
            bit = (o8 >> i) & 1
            if i != 7 or (o8 & 0x7F) != 0:   # child 7 of an otherwise empty node is inferred
                r = produced % LOOKAHEAD
                ctx = ring[r]
                ring_sel[r] = child_contexts(k1, u, n27, o8 & ((1 << i) - 1), pm, i, band,
                                             use_pred, ctx)
                ring_bit[r] = bit
                for m in range(n_in):
                    prefetch(model, ctx[m])
                prefetch(apm, apm_context(ctx))
                produced += 1
            if bit:
                k1 |= OWN[i]
            u &= ~OWN[i]
            i += 1
            if i == 8:
                i = 0
                j += 1
        if consumed == produced:
            break
        r = consumed % LOOKAHEAD
        ctx = ring[r]
        bit = ring_bit[r]
        p12, sel = predict(model, weights, ctx, ring_sel[r], s, n_in)
        actx = apm_context(ctx)
        p16, knot = refine(apm, actx, p12)
        probs[t] = p16
        bits[t] = bit
        t += 1
        apm_update(apm, actx, knot, bit)
        learn(model, weights, ctx, sel, s, n_in, p12, bit)
        consumed += 1
    return t


# Both modes go through wrappers that inline _encode_level with use_pred constant (faster, and
# numba 0.68 miscompiled the predicted variant with a runtime use_pred once model E was
# added; the reference tests catch such breakage: see docs/geometry-coding.md).
@njit(cache=True, nogil=True)
def _encode_level_intra(probs, bits, t, model, weights, apm, nbr, occ, band):
    e = np.zeros(0, np.int64)
    return _encode_level(probs, bits, t, model, weights, apm, e, e, e, nbr, occ, band, False, e,
                         e, e, np.zeros(0, np.uint8))


@njit(cache=True, nogil=True)
def _encode_level_pred(probs, bits, t, model, weights, apm, nx, ny, nz, nbr, occ, band, px,
                       py, pz, pocc):
    return _encode_level(probs, bits, t, model, weights, apm, nx, ny, nz, nbr, occ, band, True,
                         px, py, pz, pocc)


def _check_voxels(voxels: np.ndarray, depth: int) -> np.ndarray:
    if not 0 <= depth <= MAX_DEPTH:
        raise InputError(f"geometry depth {depth} outside 0..{MAX_DEPTH}")
    v = np.asarray(voxels)
    if v.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or not np.issubdtype(v.dtype, np.integer):
        raise InputError(f"voxels must be N x 3 integers, got {v.dtype} {v.shape}")
    if v.shape[0] > MAX_POINTS:
        raise InputError(f"{v.shape[0]} voxels exceed the limit of {MAX_POINTS}")
    v = v.astype(np.int64)
    if v.min() < 0 or v.max() >= (1 << depth):
        raise InputError(f"voxel coordinates must lie in [0, {1 << depth}) for depth {depth}, "
                         f"found {v.min()}..{v.max()}")
    return v


def encode_geometry(voxels: np.ndarray, depth: int, prediction: np.ndarray | None = None,
                    state: GeometryState | None = None, fresh: bool = False
                    ) -> tuple[bytes, np.ndarray]:
    """Code unique integer voxels (N x 3, each in [0, 2^depth)) losslessly.

    Returns (payload, order): `voxels[order]` is what decode_geometry returns, i.e. Morton
    order with x the most significant interleaved bit, then y, then z. With `prediction` (K x 3
    voxels on the same grid) the contexts also see the predicted occupancy; the decoder must be
    given the same prediction. `state`: where the coder starts (fresh when None); it is left as
    the payload ends, for a payload that continues from it (TOOL_CONTEXT_CARRY). `fresh`: reset
    `state` first and flag the payload so (FLAG_FRESH), for a frame that codes better so.
    """
    if fresh and state is None:
        raise InputError("a fresh start (FLAG_FRESH) is for a payload given a carried state")
    v = _check_voxels(voxels, depth)
    order = morton_order(v, depth).astype(np.int64)
    vs = v[order]
    if vs.shape[0] > 1 and np.any(np.all(vs[1:] == vs[:-1], axis=1)):
        raise InputError("voxels must be unique (merge duplicate points first)")
    header = bytes([(FLAG_PREDICTED if prediction is not None else 0)
                    | (FLAG_FRESH if fresh else 0)])
    if fresh:
        state.reset()
    plev = prediction_levels(prediction, depth)
    if vs.shape[0] == 0 or depth == 0:
        return header, order
    levels = build_levels(vs, depth)
    n_bits = 8 * sum(lv[0].shape[0] for lv in levels)
    probs = np.empty(n_bits, dtype=np.uint16)
    bits = np.empty(n_bits, dtype=np.uint8)
    gs = GeometryState() if state is None else state
    model, weights, apm = gs.model, gs.weights, gs.apm
    nx = ny = nz = np.zeros(1, dtype=np.int64)
    nbr = ROOT_NEIGHBOURS
    t = 0
    for level in range(depth):
        occ = levels[level][3]
        band = min(depth - 1 - level, 2)
        if plev is None:
            t = _encode_level_intra(probs, bits, t, model, weights, apm, nbr, occ, band)
        else:
            t = _encode_level_pred(probs, bits, t, model, weights, apm, nx, ny, nz, nbr, occ,
                                   band, *plev[level])
        if level + 1 < depth:
            nx, ny, nz, nbr = expand_level(nx, ny, nz, nbr, occ)
    cap = 2 * vs.shape[0] + 64
    while True:
        buf = np.zeros(cap, dtype=np.uint8)
        st = rc.new_encoder_state()
        rc.enc_run(st, buf, probs, bits, t)
        size = rc.enc_finish(st, buf)
        if size <= cap:
            return header + buf[:size].tobytes(), order
        cap = size

"""Encoder side of lossy predicted geometry (`--tolerance T`): which voxels a predicted frame
codes, given the target and the prediction (docs/motion-prediction.md §5).

Kept: the predicted voxels within T of the target (Euclidean, in voxels), and the target voxels
that no kept voxel comes that close to ("missed"). With prune > 0 a missed voxel is dropped when
it is a speck — at most `prune` missed voxels in its 3×3×3 neighbourhood, itself included — and
lies within 2T of a kept voxel: capture noise that costs several bits as an isolated octree leaf
(on loot, 7 % fewer bits at tolerance 1.8 for 0.05 dB of D1). Every target voxel ends within T
of the result (2T when pruned).

A numba kernel over hash sets of voxels, and a plain-Python reference
(`apply_tolerance_reference`) that a test checks it against. Not normative: the decoder never
sees this choice, only its result.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..errors import InputError
from ..morton import spread3
from .octree_common import hash_build, hash_find, hash_slot

MAX_TOLERANCE = 8.0     # voxels; the offsets to look at grow as T³ (2T for specks)
_EPS = 1e-9             # squared distances are integers: T = sqrt(2) means "at most sqrt(2)"
_LIM = 1 << 21          # coordinates must stay below this for a Morton code


def ball_offsets(radius: float) -> np.ndarray:
    """Integer offsets within `radius` (Euclidean), nearest first, ties in lexicographic order;
    a voxel's nearest neighbour is the first offset that hits (int64 K×3)."""
    r2 = math.floor((radius + _EPS) ** 2)
    r = math.isqrt(r2)
    offs = [(x, y, z) for x in range(-r, r + 1) for y in range(-r, r + 1)
            for z in range(-r, r + 1) if x * x + y * y + z * z <= r2]
    offs.sort(key=lambda o: (o[0] * o[0] + o[1] * o[1] + o[2] * o[2], o))
    return np.array(offs, dtype=np.int64).reshape(-1, 3)


_CUBE = ball_offsets(math.sqrt(3))     # the 3×3×3 neighbourhood (Chebyshev radius 1)


@njit(cache=True, inline="always")
def _code(x, y, z):
    return (spread3(x) << 2) | (spread3(y) << 1) | spread3(z)


# Occupancy is held as 8³ bricks: a small hash map from brick (Morton code >> 9) to a brick
# number, and 512 bits per brick. Most lookups of a neighbourhood fall in one or two bricks,
# so they stay in cache where a hash of single voxels would miss it on almost every lookup.

@njit(cache=True, nogil=True)
def _bricks(vox, use):
    """The voxels with use[i] as bricks: (keys, brick numbers, bits); keys -1 mark empty slots."""
    runs = 0
    last = np.int64(-1)
    for i in range(vox.shape[0]):
        if use[i]:
            b = _code(vox[i, 0], vox[i, 1], vox[i, 2]) >> 9
            if b != last:
                runs += 1      # runs of equal bricks bound the distinct bricks in any order
                last = b
    size = 1
    while size < 2 * runs + 2:
        size *= 2
    keys = np.full(size, -1, dtype=np.int64)
    ids = np.zeros(size, dtype=np.int64)
    bits = np.zeros((max(runs, 1), 8), dtype=np.int64)
    mask = size - 1
    n = 0
    for i in range(vox.shape[0]):
        if not use[i]:
            continue
        c = _code(vox[i, 0], vox[i, 1], vox[i, 2])
        b = c >> 9
        s = hash_slot(vox[i, 0] >> 3, vox[i, 1] >> 3, vox[i, 2] >> 3, mask)
        while keys[s] != -1 and keys[s] != b:
            s = (s + 1) & mask
        if keys[s] == -1:
            keys[s] = b
            ids[s] = n
            n += 1
        bits[ids[s], (c >> 6) & 7] |= np.int64(1) << (c & 63)
    return keys, ids, bits


@njit(cache=True, inline="always")
def _has(keys, ids, bits, x, y, z):
    if x < 0 or y < 0 or z < 0 or x >= _LIM or y >= _LIM or z >= _LIM:
        return False
    c = _code(x, y, z)
    b = c >> 9
    mask = keys.shape[0] - 1
    s = hash_slot(x >> 3, y >> 3, z >> 3, mask)
    while keys[s] != -1:
        if keys[s] == b:
            return (bits[ids[s], (c >> 6) & 7] >> (c & 63)) & 1 == 1
        s = (s + 1) & mask
    return False


@njit(cache=True, inline="always")
def _first_hit(keys, ids, bits, v, offs):
    """Index of the first offset (nearest first) at which v has an occupied neighbour, or -1."""
    for k in range(offs.shape[0]):
        if _has(keys, ids, bits, v[0] + offs[k, 0], v[1] + offs[k, 1], v[2] + offs[k, 2]):
            return k
    return -1


@njit(cache=True, nogil=True)
def _tolerance_kernel(target, pred, ball, ball2, cube, prune):
    """keep_pred, the ball offset to each kept predicted voxel's nearest target voxel,
    keep_target."""
    tk, ti, tb = _bricks(target, np.ones(target.shape[0], dtype=np.bool_))
    keep_pred = np.zeros(pred.shape[0], dtype=np.bool_)
    hit = np.full(pred.shape[0], -1, dtype=np.int64)
    for i in range(pred.shape[0]):
        hit[i] = _first_hit(tk, ti, tb, pred[i], ball)
        keep_pred[i] = hit[i] >= 0
    pk, pi, pb = _bricks(pred, keep_pred)
    keep_t = np.zeros(target.shape[0], dtype=np.bool_)
    for i in range(target.shape[0]):
        keep_t[i] = _first_hit(pk, pi, pb, target[i], ball) < 0
    if prune > 0:
        mk, mi, mb = _bricks(target, keep_t)
        drop = np.zeros(target.shape[0], dtype=np.bool_)
        for i in range(target.shape[0]):
            if not keep_t[i]:
                continue
            near = 0
            for k in range(cube.shape[0]):
                if _has(mk, mi, mb, target[i, 0] + cube[k, 0], target[i, 1] + cube[k, 1],
                        target[i, 2] + cube[k, 2]):
                    near += 1
            drop[i] = near <= prune and _first_hit(pk, pi, pb, target[i], ball2) >= 0
        for i in range(target.shape[0]):
            if drop[i]:
                keep_t[i] = False
    return keep_pred, hit, keep_t


@njit(cache=True, nogil=True)
def _nearest_rows(target, pred, keep_pred, hit, ball):
    """Row of each kept predicted voxel's nearest target voxel (the one its hit offset names)."""
    tx, ty, tz = target[:, 0].copy(), target[:, 1].copy(), target[:, 2].copy()
    table = hash_build(tx, ty, tz)
    out = np.full(pred.shape[0], -1, dtype=np.int64)
    for i in range(pred.shape[0]):
        if keep_pred[i]:
            k = hit[i]
            out[i] = hash_find(table, tx, ty, tz, pred[i, 0] + ball[k, 0],
                               pred[i, 1] + ball[k, 1], pred[i, 2] + ball[k, 2])
    return out


def _check(target: np.ndarray, pred: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    if not 0 <= tol <= MAX_TOLERANCE:
        raise InputError(f"tolerance {tol} is outside [0, {MAX_TOLERANCE:g}] voxels")
    t = np.ascontiguousarray(target, dtype=np.int64).reshape(-1, 3)
    p = np.ascontiguousarray(pred, dtype=np.int64).reshape(-1, 3)
    for v in (t, p):
        if len(v) and (v.min() < 0 or v.max() >= 1 << 21):
            raise InputError("voxel coordinates must lie in [0, 2^21)")
    return t, p


def _assemble(target, pred, colours, keep_pred, nearest, keep_t):
    out = np.concatenate([pred[keep_pred], target[keep_t]])
    if colours is None:
        return out, None
    return out, np.concatenate([colours[nearest[keep_pred]], colours[keep_t]])


def apply_tolerance(target: np.ndarray, pred: np.ndarray, tol: float,
                    colours: np.ndarray | None = None, prune: int = 0
                    ) -> tuple[np.ndarray, np.ndarray | None]:
    """The voxels a predicted frame codes at tolerance `tol` (unique int voxels in, unique out:
    the kept predicted voxels first, then the missed target voxels), and their colours (a kept
    predicted voxel takes its nearest target voxel's, ties broken by `ball_offsets` order)."""
    t, p = _check(target, pred, tol)
    if len(t) == 0 or len(p) == 0:
        return target, colours
    ball = ball_offsets(tol)
    keep_pred, hit, keep_t = _tolerance_kernel(t, p, ball, ball_offsets(2.0 * tol), _CUBE,
                                               int(prune))
    nearest = None if colours is None else _nearest_rows(t, p, keep_pred, hit, ball)
    return _assemble(t, p, colours, keep_pred, nearest, keep_t)


def apply_tolerance_reference(target: np.ndarray, pred: np.ndarray, tol: float,
                              colours: np.ndarray | None = None, prune: int = 0
                              ) -> tuple[np.ndarray, np.ndarray | None]:
    """Plain-Python statement of apply_tolerance (brute force: small inputs only)."""
    t, p = _check(target, pred, tol)
    if len(t) == 0 or len(p) == 0:
        return target, colours
    tl = [tuple(int(c) for c in v) for v in t]
    pl = [tuple(int(c) for c in v) for v in p]
    r2, rr2 = math.floor((tol + _EPS) ** 2), math.floor((2.0 * tol + _EPS) ** 2)

    def d2(a, b):
        return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2

    def nearest(v, pool, lim):
        """Row of the nearest voxel of pool within squared radius lim: least distance, then
        least offset (pool voxel − v) in lexicographic order; -1 if none."""
        best = None
        for j, w in enumerate(pool):
            if w is None or d2(v, w) > lim:
                continue
            key = (d2(v, w), tuple(w[k] - v[k] for k in range(3)), j)
            best = key if best is None or key < best else best
        return -1 if best is None else best[2]

    near_t = [nearest(v, tl, r2) for v in pl]
    keep_pred = np.array([r >= 0 for r in near_t], dtype=bool)
    kept = [w if k else None for w, k in zip(pl, keep_pred)]
    keep_t = np.array([nearest(v, kept, r2) < 0 for v in tl], dtype=bool)
    if prune > 0:
        missed = [v for v, k in zip(tl, keep_t) if k]
        drop = [k and sum(max(abs(v[a] - w[a]) for a in range(3)) <= 1 for w in missed) <= prune
                and nearest(v, kept, rr2) >= 0 for v, k in zip(tl, keep_t)]
        keep_t &= ~np.array(drop, dtype=bool)
    return _assemble(t, p, colours, keep_pred, np.array(near_t, dtype=np.int64), keep_t)

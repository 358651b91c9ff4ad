"""Skinning weights and fixed-point linear-blend skinning, shared by encoder and decoder.

Everything here is integer arithmetic in a specified order (docs/motion-prediction.md), so every
decoder forms the same prediction bit for bit. numpy + numba only: this is on the decoding path.
The plain-Python twins live in reference.py; tests compare them on random inputs.

A bone transform is 7 integers (w, x, y, z, tx, ty, tz): a quantised quaternion, not necessarily of
unit length, and a translation in 1/16 voxels. Bone b rotates about its pivot c_b (the key-frame
joint PARENTS[b]; joint 0 for the root bone) and then moves by t:  x' = R (x - c) + c + t.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..errors import InputError
from .skeleton_model import NUM_BONES, NUM_JOINTS, PARENTS

QUAT_BITS = 14
QUAT_ONE = 1 << QUAT_BITS          # the identity quaternion is (QUAT_ONE, 0, 0, 0)
QUAT_NORM_MIN = QUAT_ONE * QUAT_ONE // 4   # |q|^2 below this is rejected (too coarse a rotation)
ROT_BITS = 14                      # fraction bits of the fixed-point rotation matrix
TRANS_BITS = 4                     # translations are in 1/16 voxel
TRANS_MAX = 1 << 26                # |t| limit, in 1/16 voxels (2x the largest grid)
WEIGHT_BITS = 12
WEIGHT_ONE = 1 << WEIGHT_BITS      # the K weights of a voxel sum to exactly this
SKIN_TOP_K = 4                     # bones per voxel
SKIN_COORD_BITS = 12               # distances are measured on a grid of at most 2^12
SKIN_SOFTEN = 16                   # added to squared distances: no division by zero on a bone
RATIO_BITS = 16
MOTION_MAX_DEPTH = 21              # the format's largest grid; overflow analysis assumes it
WEIGHT_BLOCK = 64                  # voxels that share one bone-pruning test (not normative)
TRANSFORM_FIELDS = 7

_PIVOTS = np.array([0] + list(PARENTS[1:]), dtype=np.int64)
_PARENTS = np.array([0] + list(PARENTS[1:]), dtype=np.int64)


def identity_transforms() -> np.ndarray:
    """Transforms (NUM_BONES × 7) that leave every voxel where it is."""
    t = np.zeros((NUM_BONES, TRANSFORM_FIELDS), dtype=np.int64)
    t[:, 0] = QUAT_ONE
    return t


def derived_w(x: int, y: int, z: int) -> int:
    """The w that makes (w, x, y, z) a unit quaternion on the QUAT_ONE scale, rounded down:
    floor(sqrt(QUAT_ONE^2 - x^2 - y^2 - z^2)), 0 when that is negative (TOOL_MOTION_STEPS).
    Exact integer square root: the same on every machine."""
    return math.isqrt(max(0, QUAT_ONE * QUAT_ONE - x * x - y * y - z * z))


def transform_problem(transforms_q: np.ndarray) -> str | None:
    """Why `transforms_q` is not a legal set of bone transforms, or None when it is."""
    t = np.asarray(transforms_q)
    if t.shape != (NUM_BONES, TRANSFORM_FIELDS) or t.dtype.kind not in "iu":
        return (f"bone transforms must be integers of shape ({NUM_BONES}, 7), "
                f"found {t.dtype} {t.shape}")
    t = t.astype(np.int64)
    q = t[:, :4]
    if np.any(q[:, 0] < 0) or np.any(np.abs(q) > QUAT_ONE):
        return f"quaternion components must lie in [-{QUAT_ONE}, {QUAT_ONE}] with w >= 0"
    if np.any(np.sum(q * q, axis=1) < QUAT_NORM_MIN):
        return f"quaternion |q|^2 below {QUAT_NORM_MIN}"
    if np.any(np.abs(t[:, 4:]) > TRANS_MAX):
        return f"translation beyond +-{TRANS_MAX} sixteenths of a voxel"
    return None


def check_depth(depth: int) -> None:
    if not (isinstance(depth, (int, np.integer)) and 1 <= depth <= MOTION_MAX_DEPTH):
        raise InputError(f"grid depth must be 1..{MOTION_MAX_DEPTH}, found {depth!r}")


def check_joints(joints_q: np.ndarray, depth: int) -> np.ndarray:
    j = np.asarray(joints_q)
    if j.shape != (NUM_JOINTS, 3) or j.dtype.kind not in "iu":
        raise InputError(f"key joints must be integers of shape ({NUM_JOINTS}, 3), "
                         f"found {j.dtype} {j.shape}")
    j = j.astype(np.int64)
    if j.min() < 0 or j.max() >= (1 << depth):
        raise InputError(f"key joints must lie on the 2^{depth} grid")
    return j


def check_voxels(voxels: np.ndarray, depth: int) -> np.ndarray:
    """`voxels` as a contiguous int64 N×3 array on the 2^depth grid, or InputError."""
    check_depth(depth)
    v = np.asarray(voxels)
    if v.ndim != 2 or v.shape[1] != 3 or v.dtype.kind not in "iu":
        raise InputError(f"voxels must be integers of shape (N, 3), found {v.dtype} {v.shape}")
    v = np.ascontiguousarray(v, dtype=np.int64)
    if v.shape[0] and (v.min() < 0 or v.max() >= (1 << depth)):
        raise InputError(f"voxels must lie on the 2^{depth} grid")
    return v


# --- skinning weights ---------------------------------------------------------------------

@njit(cache=True, inline="always")
def _seg_dist2(vx, vy, vz, px, py, pz, qx, qy, qz, ex, ey, ez, ln, bound):
    """Squared voxel-to-segment distance as specified (floored). With bound >= 0, returns
    `bound` instead when the distance is at least that and needs a division (the caller drops
    such a bone anyway)."""
    ux = vx - px
    uy = vy - py
    uz = vz - pz
    s = ux * ex + uy * ey + uz * ez
    if ln == 0 or s <= 0:
        return ux * ux + uy * uy + uz * uz
    if s >= ln:
        jx = vx - qx
        jy = vy - qy
        jz = vz - qz
        return jx * jx + jy * jy + jz * jz
    num = (ux * ux + uy * uy + uz * uz) * ln - s * s
    # floor(num / ln) >= bound  <=>  num >= bound * ln: divide only when it can matter.
    if bound >= 0 and num >= bound * ln:
        return bound
    return num // ln


@njit(cache=True, nogil=True)
def _weights_kernel(vox, seg_p, seg_j, shift, k, bones_out, weights_out):
    nb = seg_p.shape[0]
    ex = seg_j[:, 0] - seg_p[:, 0]
    ey = seg_j[:, 1] - seg_p[:, 1]
    ez = seg_j[:, 2] - seg_p[:, 2]
    seg_len2 = ex * ex + ey * ey + ez * ez
    seg_lo = np.minimum(seg_p, seg_j)
    seg_hi = np.maximum(seg_p, seg_j)
    best_d = np.empty(k, dtype=np.int64)
    best_b = np.empty(k, dtype=np.int64)
    raw = np.empty(k, dtype=np.int64)
    upper = np.empty(nb, dtype=np.int64)
    lower = np.empty(nb, dtype=np.int64)
    cand = np.empty(nb, dtype=np.int64)
    n = vox.shape[0]
    for start in range(0, n, WEIGHT_BLOCK):
        stop = min(start + WEIGHT_BLOCK, n)
        # Exact pruning for a block of voxels (same result as testing every bone): over the
        # block's box, a bone's distance is at most its largest corner distance (distance to a
        # segment is convex) and at least the box-to-segment-box gap. A bone whose lower bound
        # exceeds the k-th smallest upper bound cannot be among any voxel's k nearest.
        lo0 = hi0 = vox[start, 0] >> shift
        lo1 = hi1 = vox[start, 1] >> shift
        lo2 = hi2 = vox[start, 2] >> shift
        for i in range(start + 1, stop):
            a = vox[i, 0] >> shift
            b_ = vox[i, 1] >> shift
            c = vox[i, 2] >> shift
            lo0 = min(lo0, a)
            hi0 = max(hi0, a)
            lo1 = min(lo1, b_)
            hi1 = max(hi1, b_)
            lo2 = min(lo2, c)
            hi2 = max(hi2, c)
        for b in range(nb):
            worst = np.int64(0)
            for corner in range(8):
                cx = hi0 if corner & 4 else lo0
                cy = hi1 if corner & 2 else lo1
                cz = hi2 if corner & 1 else lo2
                d = _seg_dist2(cx, cy, cz, seg_p[b, 0], seg_p[b, 1], seg_p[b, 2],
                               seg_j[b, 0], seg_j[b, 1], seg_j[b, 2], ex[b], ey[b], ez[b],
                               seg_len2[b], -1)
                worst = max(worst, d)
            upper[b] = worst
            g0 = max(seg_lo[b, 0] - hi0, lo0 - seg_hi[b, 0], 0)
            g1 = max(seg_lo[b, 1] - hi1, lo1 - seg_hi[b, 1], 0)
            g2 = max(seg_lo[b, 2] - hi2, lo2 - seg_hi[b, 2], 0)
            lower[b] = g0 * g0 + g1 * g1 + g2 * g2
        kth = np.sort(upper)[k - 1]
        nc = 0
        for b in range(nb):
            if lower[b] <= kth:
                cand[nc] = b
                nc += 1
        for i in range(start, stop):
            vx = vox[i, 0] >> shift
            vy = vox[i, 1] >> shift
            vz = vox[i, 2] >> shift
            count = 0
            for ci in range(nc):
                b = cand[ci]
                bound = best_d[k - 1] if count == k else -1
                d2 = _seg_dist2(vx, vy, vz, seg_p[b, 0], seg_p[b, 1], seg_p[b, 2],
                                seg_j[b, 0], seg_j[b, 1], seg_j[b, 2], ex[b], ey[b], ez[b],
                                seg_len2[b], bound)
                # Keep the k smallest (d2, b) in order; b rises, so ties keep the lower bone.
                if count < k:
                    pos = count
                    count += 1
                elif d2 < best_d[k - 1]:
                    pos = k - 1
                else:
                    continue
                while pos > 0 and best_d[pos - 1] > d2:
                    best_d[pos] = best_d[pos - 1]
                    best_b[pos] = best_b[pos - 1]
                    pos -= 1
                best_d[pos] = d2
                best_b[pos] = b
            d0 = best_d[0] + SKIN_SOFTEN
            total = 0
            for m in range(k):
                r = (d0 << RATIO_BITS) // (best_d[m] + SKIN_SOFTEN)
                raw[m] = (r * r) >> RATIO_BITS
                total += raw[m]
            rest = 0
            for m in range(1, k):
                w = (raw[m] << WEIGHT_BITS) // total
                weights_out[i, m] = w
                rest += w
            weights_out[i, 0] = WEIGHT_ONE - rest
            for m in range(k):
                bones_out[i, m] = best_b[m]


def bone_segments(joints_q: np.ndarray, shift: int) -> tuple[np.ndarray, np.ndarray]:
    """Per bone, the segment ends (parent joint, joint) on the distance grid (>> shift).

    Bone 0 (the root) is the single point at joint 0."""
    j = np.asarray(joints_q, dtype=np.int64) >> shift
    return np.ascontiguousarray(j[_PARENTS]), np.ascontiguousarray(j)


def skinning_weights(voxels: np.ndarray, joints_q: np.ndarray, depth: int,
                     k: int = SKIN_TOP_K) -> tuple[np.ndarray, np.ndarray]:
    """Per voxel, its k nearest bones (uint8, N×k, nearest first) and integer weights (int32,
    N×k) summing to exactly WEIGHT_ONE, falling off as 1/(d^2 + SKIN_SOFTEN)^2 with d the
    voxel's distance to the bone segment. Depends only on the key frame: compute once per GOP."""
    v = check_voxels(voxels, depth)
    j = check_joints(joints_q, depth)
    if not (isinstance(k, (int, np.integer)) and 1 <= k <= 4):
        raise InputError(f"bones per voxel must be 1..4, found {k!r}")
    shift = max(0, depth - SKIN_COORD_BITS)
    seg_p, seg_j = bone_segments(j, shift)
    bones = np.empty((v.shape[0], k), dtype=np.uint8)
    weights = np.empty((v.shape[0], k), dtype=np.int32)
    _weights_kernel(v, seg_p, seg_j, shift, k, bones, weights)
    return bones, weights


# --- fixed-point bone transforms and blending -----------------------------------------------

@njit(cache=True, nogil=True)
def _round_div(a, b):
    """a / b rounded half up (b > 0), with floor division: exact for any sign of a."""
    return (2 * a + b) // (2 * b)


@njit(cache=True, nogil=True)
def rotation_matrix_q(w, x, y, z):
    """The rotation of quaternion (w, x, y, z) as a 3×3 int64 matrix with ROT_BITS fraction bits.

    The matrix of a non-unit quaternion is its integer polynomial matrix divided by |q|^2, so any
    integer quaternion gives a rotation; each entry is rounded once (half up). No trigonometry."""
    n = w * w + x * x + y * y + z * z
    m = np.empty((3, 3), dtype=np.int64)
    m[0, 0] = w * w + x * x - y * y - z * z
    m[0, 1] = 2 * (x * y - w * z)
    m[0, 2] = 2 * (x * z + w * y)
    m[1, 0] = 2 * (x * y + w * z)
    m[1, 1] = w * w - x * x + y * y - z * z
    m[1, 2] = 2 * (y * z - w * x)
    m[2, 0] = 2 * (x * z - w * y)
    m[2, 1] = 2 * (y * z + w * x)
    m[2, 2] = w * w - x * x - y * y + z * z
    for r in range(3):
        for c in range(3):
            m[r, c] = _round_div(m[r, c] << ROT_BITS, n)
    return m


@njit(cache=True, nogil=True)
def _bone_affines_kernel(transforms, pivots_xyz, rot, off):
    for b in range(transforms.shape[0]):
        m = rotation_matrix_q(transforms[b, 0], transforms[b, 1], transforms[b, 2],
                              transforms[b, 3])
        for r in range(3):
            acc = pivots_xyz[b, r] << ROT_BITS
            for c in range(3):
                rot[b, r, c] = m[r, c]
                acc -= m[r, c] * pivots_xyz[b, c]
            off[b, r] = acc + (transforms[b, 4 + r] << (ROT_BITS - TRANS_BITS))


def bone_affines(transforms_q: np.ndarray, joints_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per bone, the fixed-point affine map x -> (A x + o) / 2^ROT_BITS equal to
    R (x - c) + c + t, with A (NUM_BONES×3×3) and o (NUM_BONES×3) exact int64."""
    t = np.ascontiguousarray(transforms_q, dtype=np.int64)
    pivots = np.ascontiguousarray(np.asarray(joints_q, dtype=np.int64)[_PIVOTS])
    rot = np.empty((NUM_BONES, 3, 3), dtype=np.int64)
    off = np.empty((NUM_BONES, 3), dtype=np.int64)
    _bone_affines_kernel(t, pivots, rot, off)
    return rot, off


@njit(cache=True, nogil=True)
def _skin_kernel(vox, bones, weights, rot, off, out):
    shift = ROT_BITS + WEIGHT_BITS
    half = np.int64(1) << (shift - 1)
    k = bones.shape[1]
    for i in range(vox.shape[0]):
        x = vox[i, 0]
        y = vox[i, 1]
        z = vox[i, 2]
        ax = np.int64(0)
        ay = np.int64(0)
        az = np.int64(0)
        for m in range(k):
            b = bones[i, m]
            w = np.int64(weights[i, m])
            ax += w * (rot[b, 0, 0] * x + rot[b, 0, 1] * y + rot[b, 0, 2] * z + off[b, 0])
            ay += w * (rot[b, 1, 0] * x + rot[b, 1, 1] * y + rot[b, 1, 2] * z + off[b, 1])
            az += w * (rot[b, 2, 0] * x + rot[b, 2, 1] * y + rot[b, 2, 2] * z + off[b, 2])
        out[i, 0] = (ax + half) >> shift
        out[i, 1] = (ay + half) >> shift
        out[i, 2] = (az + half) >> shift


def skin_voxels(voxels: np.ndarray, bones: np.ndarray, weights: np.ndarray,
                transforms_q: np.ndarray, joints_q: np.ndarray) -> np.ndarray:
    """Linear-blend skinning in fixed point: each voxel's weighted sum of its bones' affine
    images, rounded half up once to a voxel coordinate (int64 N×3, may leave the grid)."""
    v = np.ascontiguousarray(voxels, dtype=np.int64)
    problem = transform_problem(transforms_q)
    if problem:
        raise InputError(problem)
    if bones.shape != weights.shape or bones.shape[0] != v.shape[0]:
        raise InputError("bones and weights must be N×K like the voxels")
    if bones.size and int(bones.max()) >= NUM_BONES:
        raise InputError(f"bone index beyond {NUM_BONES - 1}")
    rot, off = bone_affines(transforms_q, joints_q)
    out = np.empty_like(v)
    _skin_kernel(v, np.ascontiguousarray(bones), np.ascontiguousarray(weights), rot, off, out)
    return out

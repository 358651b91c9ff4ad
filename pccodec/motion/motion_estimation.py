"""Encoder-side motion estimation: bone transforms from two skeletons, then refined against the
target voxels the way a video encoder searches motion vectors (scipy allowed: encoder only).

1. Initial guess from the skeletons: the root bone by a Kabsch fit of the torso joints, every
   other bone by the smallest rotation taking its key direction (after its parent's rotation) to
   its target direction — axis from the cross product, angle from atan2 — about its parent
   joint, and the parent joint's displacement as translation.
2. Refinement, per bone: trimmed point-to-plane ICP (key voxels the bone dominates → nearest
   target voxels → a damped linearised rigid step along the target's normals; point-to-point
   ICP needed 128 iterations for the bits 40 of these reach on loot); then, from the guess or
   one of the ICP fits (after 4, 12 and 40 iterations), whichever the
   decoder's fixed-point skinning scores better on that bone's voxels (motion_search), a
   pattern search over the bone's 6 rigid parameters down to 1/4 voxel, like a video encoder's
   motion-vector search. The refined set is kept only when the decoder's own predict_frame
   then leaves fewer residual voxels than the guess.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from .predict import ReferenceSkin, reference_skin, predict_frame
from .skeleton_model import NUM_BONES, NUM_JOINTS, PARENTS
from .skinning_common import (QUAT_BITS, QUAT_ONE, ROT_BITS, TRANS_BITS, TRANS_MAX, WEIGHT_BITS,
                              WEIGHT_ONE, _bone_affines_kernel, bone_affines, check_voxels,
                              derived_w, transform_problem)
from .motion_search import bone_score, cell_table, split_blend
from .motion_syntax import MOTION_SHIFT_MAX
from ..morton import morton_codes

ROOT_FIT_JOINTS = (1, 5, 9, 10, 11)   # joints that move rigidly with the upper torso
ICP_SNAPSHOTS = (4, 12, 40)           # ICP fits offered to the search, by iteration count
ICP_DAMPING = 1e-5                    # of the 6×6 normal equations, relative to their trace
ICP_CONVERGED = 0.02                  # voxels: a step moving a bone less than this ends ICP
ICP_LEVER = 50.0                      # voxels: rotation step × this counts as a movement
ICP_SAMPLES = 600                     # key voxels per bone in the ICP (a subsample)
NORMAL_NEIGHBOURS = 10                # target points in a normal's plane fit
ICP_MIN_POINTS = 30
ICP_DOMINANT = WEIGHT_ONE // 2        # a voxel takes part in its nearest bone's ICP above this
ICP_TRIM_FACTOR = 2.5                 # drop pairs farther than this × the median distance
ICP_TRIM_MIN = 2.0                    # ... but never trim below this many voxels
SEARCH_STEPS = (1.0, 0.5, 0.25)       # pattern-search steps, voxels (rotations: at the radius)
SEARCH_MOVES = 3                      # improving moves per step size
SEARCH_SAMPLES = 6000                 # key voxels per bone scored in the search (a subsample)
SEARCH_MIN_WEIGHT = WEIGHT_ONE // 16  # voxels a bone moves less than this are left out
SEARCH_MARGIN = 4                     # target voxels this far around the bone's cells are looked up


def quantise_skeleton(joints_float: np.ndarray, depth: int) -> np.ndarray:
    """A frame's joints (20×3, voxel units) rounded onto the 2^depth grid (int64), as SKEL
    carries them."""
    j = np.asarray(joints_float, dtype=np.float64)
    if j.shape != (NUM_JOINTS, 3) or not np.all(np.isfinite(j)):
        raise InputError(f"a skeleton must be {NUM_JOINTS}×3 finite numbers, found {j.shape}")
    return np.clip(np.floor(j + 0.5), 0, (1 << depth) - 1).astype(np.int64)


# --- rotations (floating point: encoder side only) ---------------------------------------

def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, stable everywhere).
    Plain floats: the search calls this thousands of times per frame."""
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    tr = a + e + i
    k = max(range(4), key=[tr, a, e, i].__getitem__)
    if k == 0:
        r = math.sqrt(1.0 + tr) * 2
        q = (0.25 * r, (h - f) / r, (c - g) / r, (d - b) / r)
    elif k == 1:
        r = math.sqrt(1.0 + a - e - i) * 2
        q = ((h - f) / r, 0.25 * r, (b + d) / r, (c + g) / r)
    elif k == 2:
        r = math.sqrt(1.0 + e - a - i) * 2
        q = ((c - g) / r, (b + d) / r, 0.25 * r, (f + h) / r)
    else:
        r = math.sqrt(1.0 + i - a - e) * 2
        q = ((d - b) / r, (c + g) / r, (f + h) / r, 0.25 * r)
    n = math.sqrt(sum(v * v for v in q))
    sign = -1.0 if q[0] < 0 else 1.0
    return np.array([sign * v / n for v in q])


def _axis_angle_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking direction a to direction b (identity when either is ~0)."""
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-9 or nb < 1e-9:
        return np.eye(3)
    a, b = a / na, b / nb
    axis = np.cross(a, b)
    s = np.linalg.norm(axis)
    c = float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Opposite directions: half a turn about any axis perpendicular to a.
        perp = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        axis, s, c = perp / np.linalg.norm(perp), 0.0, -1.0
        theta = np.pi
    else:
        axis = axis / s
        theta = np.arctan2(s, c)
    return axis_rotation(axis, theta)


def axis_rotation(axis: np.ndarray, theta: float) -> np.ndarray:
    """Rotation by theta about a unit axis (Rodrigues)."""
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * (kx @ kx)


def _kabsch(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least-squares rigid map dst ≈ R src + t."""
    w = w / w.sum()
    ms, md = w @ src, w @ dst
    h = (src - ms).T @ ((dst - md) * w[:, None])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, md - r @ ms


# --- float bone transforms <-> the quantised syntax ----------------------------------------

def _pivots(joints_q: np.ndarray) -> np.ndarray:
    return joints_q[[0] + list(PARENTS[1:])].astype(np.float64)


def motion_steps(depth: int) -> tuple[int, int]:
    """The (rot_shift, trans_shift) lattice a TOOL_MOTION_STEPS encoder puts bone motion on at
    grid depth `depth`. Rounding x, y, z to 2^(12 - depth) / QUAT_ONE turns a bone by at most
    about 0.43 / 2^depth radians, so a voxel half the grid from its pivot moves at most 0.22
    voxel (limbs are far shorter); translations go in quarter voxels, the motion search's finest
    step. On the walk this halves the bone motion's bytes; the residual does not grow beyond
    the search's own noise (docs/motion-prediction.md §7)."""
    return min(MOTION_SHIFT_MAX, max(0, QUAT_BITS - 2 - depth)), 2


def _quantise_bone(rot: np.ndarray, shift: np.ndarray, pivot: np.ndarray,
                   steps: tuple[int, int] | None = None) -> np.ndarray:
    """The rigid map x -> R x + s as the 7 integers (q, t) of a bone pivoting at `pivot`.
    With `steps` = (rot_shift, trans_shift), x, y, z and t are multiples of 2^rot_shift and
    2^trans_shift, and w is the one bone_motion derives from them (TOOL_MOTION_STEPS)."""
    out = np.empty(7, dtype=np.int64)
    q = _matrix_to_quat(rot)
    t = (shift + rot @ pivot - pivot) * (1 << TRANS_BITS)      # R(x - c) + c + t = R x + s
    if steps is None:
        qi = np.round(q * QUAT_ONE).astype(np.int64)
        qi[0] = max(qi[0], 0)
        out[:4] = qi
        out[4:] = np.clip(np.round(t), -TRANS_MAX, TRANS_MAX)
        return out
    rs, ts = steps
    v = np.round(q[1:] * (QUAT_ONE >> rs)).astype(np.int64) << rs
    out[1:4] = v
    out[0] = derived_w(*v.tolist())
    out[4:] = np.clip(np.round(t / (1 << ts)).astype(np.int64) << ts, -TRANS_MAX, TRANS_MAX)
    return out


def quantise_transforms(rots: np.ndarray, shifts: np.ndarray, joints_q: np.ndarray,
                        steps: tuple[int, int] | None = None) -> np.ndarray:
    """Absolute rigid maps x -> R x + s per bone, as the (q, t) syntax about each pivot (on the
    `steps` lattice when given, see _quantise_bone)."""
    piv = _pivots(joints_q)
    out = np.stack([_quantise_bone(rots[b], shifts[b], piv[b], steps)
                    for b in range(NUM_BONES)])
    assert transform_problem(out) is None
    return out


def _dequantise(transforms_q: np.ndarray, joints_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    piv = _pivots(joints_q)
    rots = np.stack([_quat_to_matrix(transforms_q[b, :4].astype(np.float64))
                     for b in range(NUM_BONES)])
    t = transforms_q[:, 4:] / float(1 << TRANS_BITS)
    shifts = np.stack([t[b] + piv[b] - rots[b] @ piv[b] for b in range(NUM_BONES)])
    return rots, shifts


def initial_motion(ref_joints_q: np.ndarray, target_joints: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Per bone, rotation matrix and shift (x -> R x + s) from the two skeletons."""
    kj = np.asarray(ref_joints_q, dtype=np.float64)
    tj = np.asarray(target_joints, dtype=np.float64)
    rots = np.zeros((NUM_BONES, 3, 3))
    idx = list(ROOT_FIT_JOINTS)
    src, dst = kj[idx] - kj[0], tj[idx] - tj[0]
    if np.linalg.matrix_rank(src, tol=1e-6) >= 2 and np.linalg.matrix_rank(dst, tol=1e-6) >= 2:
        rots[0] = _kabsch(src, dst, np.ones(len(idx)))[0]
    else:
        rots[0] = np.eye(3)
    for b in range(1, NUM_BONES):
        p = PARENTS[b]
        parent_rot = rots[p]
        rots[b] = _axis_angle_matrix(parent_rot @ (kj[b] - kj[p]), tj[b] - tj[p]) @ parent_rot
    piv = _pivots(np.asarray(ref_joints_q))
    tpiv = tj[[0] + list(PARENTS[1:])]
    shifts = np.stack([tpiv[b] - rots[b] @ piv[b] for b in range(NUM_BONES)])
    return rots, shifts


# --- residual measure --------------------------------------------------------------------

def target_codes(target_voxels: np.ndarray, depth: int) -> np.ndarray:
    """Sorted unique Morton codes of the target frame."""
    codes = np.sort(morton_codes(check_voxels(target_voxels, depth)))
    if codes.size < 2:
        return codes
    return codes[np.concatenate(([True], codes[1:] != codes[:-1]))]


def residual_count(pred_voxels: np.ndarray, codes_t: np.ndarray) -> int:
    """|target XOR prediction| in voxels, with `codes_t` from target_codes."""
    codes_p = morton_codes(np.ascontiguousarray(pred_voxels, dtype=np.int64))
    pos = np.searchsorted(codes_t, codes_p)
    pos[pos == codes_t.shape[0]] = 0
    common = int(np.count_nonzero(codes_t[pos] == codes_p)) if codes_t.size else 0
    return int(codes_p.shape[0] + codes_t.shape[0] - 2 * common)


# --- refinement ------------------------------------------------------------------------------

class _Normals:
    """Surface normals of the target points, computed on first use (a fit touches few)."""

    def __init__(self, tree: cKDTree, pts: np.ndarray) -> None:
        self.tree, self.pts = tree, pts
        self.n = np.full(pts.shape, np.nan)

    def __call__(self, idx: np.ndarray) -> np.ndarray:
        need = np.unique(idx[np.isnan(self.n[idx, 0])])
        if need.size:
            _, nb = self.tree.query(self.pts[need], k=NORMAL_NEIGHBOURS)
            nbp = self.pts[nb] - self.pts[nb].mean(axis=1, keepdims=True)
            cov = np.einsum("mki,mkj->mij", nbp, nbp)
            self.n[need] = np.linalg.eigh(cov)[1][:, :, 0]
        return self.n[idx]


def _icp_bone(src: np.ndarray, wts: np.ndarray, tree: cKDTree, target: np.ndarray,
              normals: _Normals, rot: np.ndarray, shift: np.ndarray
              ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Trimmed point-to-plane ICP of one bone's key voxels, linearised and damped (sliding
    along a limb, which the surface does not constrain, is left alone). Returns the fit after
    each of ICP_SNAPSHOTS iterations (the last one repeated once it has converged): the
    search scores them all, since the distance ICP minimises is not the residual."""
    out = []
    for it in range(1, ICP_SNAPSHOTS[-1] + 1):
        moved = src @ rot.T + shift
        dist, nn = tree.query(moved, k=1)
        lim = max(ICP_TRIM_MIN, ICP_TRIM_FACTOR * float(np.median(dist)))
        keep = dist <= lim
        if np.count_nonzero(keep) < ICP_MIN_POINTS:
            break
        p, q, w = moved[keep], target[nn[keep]], wts[keep]
        n = normals(nn[keep])
        c = (w @ p) / w.sum()
        a = np.hstack([np.cross(p - c, n), n])
        b = np.einsum("ij,ij->i", q - p, n)
        aw = a * w[:, None]
        h = aw.T @ a
        h += np.eye(6) * (ICP_DAMPING * np.trace(h) / 6 + 1e-9)
        x = np.linalg.solve(h, aw.T @ b)
        angle = float(np.linalg.norm(x[:3]))
        d = axis_rotation(x[:3] / angle, angle) if angle > 1e-12 else np.eye(3)
        rot, shift = d @ rot, d @ (shift - c) + c + x[3:]
        if it in ICP_SNAPSHOTS:
            out.append((rot, shift))
        if angle * ICP_LEVER + float(np.linalg.norm(x[3:])) < ICP_CONVERGED:
            break
    return out + [(rot, shift)] * (len(ICP_SNAPSHOTS) - len(out))


def _icp_all(kv: np.ndarray, skin: ReferenceSkin, rots: np.ndarray, shifts: np.ndarray,
             tv: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per bone, the ICP fits of the key voxels it dominates (a subsample): arrays of
    len(ICP_SNAPSHOTS) rotation sets and shift sets, the skeleton's guess where a bone
    dominates too few voxels."""
    # Every other target voxel is plenty for a fit the search then polishes; halves the tree.
    target_f = tv[::2].astype(np.float64)
    tree = cKDTree(target_f)
    normals = _Normals(tree, target_f)
    k = len(ICP_SNAPSHOTS)
    cand_r, cand_s = np.repeat(rots[None], k, axis=0), np.repeat(shifts[None], k, axis=0)
    top = skin.bones[:, 0]
    w0 = skin.weights[:, 0]
    for b in range(NUM_BONES):
        idx = np.flatnonzero((top == b) & (w0 >= ICP_DOMINANT))
        if idx.size < ICP_MIN_POINTS:
            continue
        if idx.size > ICP_SAMPLES:
            idx = rng.choice(idx, ICP_SAMPLES, replace=False)
        fits = _icp_bone(kv[idx].astype(np.float64), w0[idx].astype(np.float64), tree,
                         target_f, normals, rots[b], shifts[b])
        for m, (r, t) in enumerate(fits):
            cand_r[m, b], cand_s[m, b] = r, t
    return cand_r, cand_s


def _small_rotation(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i] = r[j, j] = c
    r[i, j], r[j, i] = -s, s
    return r


def _search_bones(kv: np.ndarray, skin: ReferenceSkin, kj: np.ndarray, rots: np.ndarray,
                  shifts: np.ndarray, icp_r: np.ndarray, icp_s: np.ndarray, tv: np.ndarray,
                  depth: int, rng: np.random.Generator, steps: tuple[int, int] | None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per bone in turn (the others at their latest values): start from the skeleton guess or
    the ICP fit, whichever scores better, then a pattern search over the 6 rigid parameters.
    Every candidate is scored as it would be coded (quantised on `steps`)."""
    rots, shifts = rots.copy(), shifts.copy()
    piv = _pivots(kj)
    rot_q, off_q = bone_affines(quantise_transforms(rots, shifts, kj, steps), kj)
    scale = float(1 << (ROT_BITS + WEIGHT_BITS))
    one_rot = np.empty((1, 3, 3), dtype=np.int64)
    one_off = np.empty((1, 3), dtype=np.int64)
    tag = 0
    # Voxels per bone (weight >= SEARCH_MIN_WEIGHT), grouped in one sort.
    rows, cols = np.nonzero(skin.weights >= SEARCH_MIN_WEIGHT)
    bone_of = skin.bones[rows, cols].astype(np.int64)
    order = np.argsort(bone_of, kind="stable")
    rows, bone_of = rows[order], bone_of[order]
    bounds = np.searchsorted(bone_of, np.arange(NUM_BONES + 1))
    tv = tv[np.argsort(tv[:, 0], kind="stable")]
    tx = np.ascontiguousarray(tv[:, 0])     # searchsorted would copy a strided column per call
    for b in range(NUM_BONES):
        sel = rows[bounds[b]:bounds[b + 1]]
        if sel.size < ICP_MIN_POINTS:
            continue
        if sel.size > SEARCH_SAMPLES:
            sel = rng.choice(sel, SEARCH_SAMPLES, replace=False)
        sel = np.sort(sel)
        vb = np.ascontiguousarray(kv[sel])
        acc, wb = split_blend(vb, np.ascontiguousarray(skin.bones[sel]),
                              np.ascontiguousarray(skin.weights[sel]), rot_q, off_q, b)
        cur = (acc + wb[:, None] * (vb @ rot_q[b].T + off_q[b])) / scale
        lo = np.floor(cur.min(axis=0)) - SEARCH_MARGIN
        hi = np.ceil(cur.max(axis=0)) + SEARCH_MARGIN
        near = tv[np.searchsorted(tx, lo[0]):np.searchsorted(tx, hi[0], "right")]
        near = near[np.all((near >= lo) & (near <= hi), axis=1)]
        table = cell_table(morton_codes(near))
        size = 1 << int(2 * vb.shape[0] + 2).bit_length()
        seen_keys = np.zeros(size, dtype=np.int64)
        seen_tags = np.zeros(size, dtype=np.int64)
        centre = cur.mean(axis=0)
        radius = max(1.0, float(np.sqrt(np.mean(np.sum((cur - centre) ** 2, axis=1)))))

        def score(r: np.ndarray, s_: np.ndarray) -> int:
            nonlocal tag
            tag += 1
            t7 = _quantise_bone(r, s_, piv[b], steps)
            _bone_affines_kernel(t7[None], piv[b][None].astype(np.int64), one_rot, one_off)
            return int(bone_score(vb, acc, wb, one_rot[0], one_off[0], depth, table,
                                  seen_keys, seen_tags, tag))

        r_b, s_b = rots[b], shifts[b]
        best = score(r_b, s_b)
        for m in range(icp_r.shape[0]):
            icp_score = score(icp_r[m, b], icp_s[m, b])
            if icp_score < best:
                best, r_b, s_b = icp_score, icp_r[m, b], icp_s[m, b].copy()
        for step in SEARCH_STEPS:
            for _ in range(SEARCH_MOVES):
                moved = False
                for p in range(6):
                    for sign in (1.0, -1.0):
                        if p < 3:
                            cand_r, cand_s = r_b, s_b.copy()
                            cand_s[p] += sign * step
                        else:
                            d = _small_rotation(p - 3, sign * step / radius)
                            cand_r, cand_s = d @ r_b, d @ (s_b - centre) + centre
                        sc = score(cand_r, cand_s)
                        if sc < best:
                            best, r_b, s_b, moved = sc, cand_r, cand_s, True
                            break
                if not moved:
                    break
        rots[b], shifts[b] = r_b, s_b
        t7 = _quantise_bone(r_b, s_b, piv[b], steps)
        _bone_affines_kernel(t7[None], piv[b][None].astype(np.int64), one_rot, one_off)
        rot_q[b], off_q[b] = one_rot[0], one_off[0]
    return rots, shifts


def estimate_motion(ref_voxels: np.ndarray, ref_joints: np.ndarray, target_voxels: np.ndarray,
                    target_joints: np.ndarray, depth: int, refine: bool = True,
                    skin: ReferenceSkin | None = None, seed: int = 0,
                    stats: dict | None = None, steps: tuple[int, int] | None = None
                    ) -> np.ndarray:
    """Quantised bone transforms (NUM_BONES×7) predicting `target_voxels` from the reference.

    `ref_joints` may be float (it is quantised with quantise_skeleton, as the stream
    carries it); `skin` is the reference's ReferenceSkin when the caller already has it.
    `stats`, when given, receives the residual voxel counts of the initial and refined motion.
    `steps`: the (rot_shift, trans_shift) lattice of a TOOL_MOTION_STEPS stream (motion_steps),
    None for the full precision of earlier streams."""
    kv = check_voxels(ref_voxels, depth)
    kj = quantise_skeleton(ref_joints, depth)
    tj = np.asarray(target_joints, dtype=np.float64)
    if tj.shape != (NUM_JOINTS, 3) or not np.all(np.isfinite(tj)):
        raise InputError(f"target skeleton must be {NUM_JOINTS}×3 finite numbers")
    rots, shifts = initial_motion(kj, tj)
    first_q = quantise_transforms(rots, shifts, kj, steps)
    if not refine:
        return first_q
    if skin is None:
        skin = reference_skin(kv, kj, depth)
    tv = check_voxels(target_voxels, depth)
    codes_t = target_codes(tv, depth)
    first = residual_count(predict_frame(kv, None, kj, first_q, depth, skin)[0], codes_t)
    rng = np.random.default_rng(seed)
    rots, shifts = _dequantise(first_q, kj)
    icp_r, icp_s = _icp_all(kv, skin, rots, shifts, tv, rng)
    s_rots, s_shifts = _search_bones(kv, skin, kj, rots, shifts, icp_r, icp_s, tv, depth, rng,
                                     steps)
    refined_q = quantise_transforms(s_rots, s_shifts, kj, steps)
    refined = residual_count(predict_frame(kv, None, kj, refined_q, depth, skin)[0], codes_t)
    if stats is not None:
        stats["initial"] = first
        stats["refined"] = min(first, refined)
    # The bone-local scores ignore how bones' cells overlap: keep the guess if that misled.
    return refined_q if refined < first else first_q

"""Plain-Python reference of skinning weights, fixed-point skinning, voxelisation and the
block_motion() reader.

Written straight from docs/motion-prediction.md with Python integers (no overflow, no numpy in
the arithmetic), for tests to compare with the numba kernels bit for bit. Slow on purpose.
"""
from __future__ import annotations

from ..entropy.model_common import OVERRUN_SLACK
from ..entropy.reference import RefDecoder, RefModel
from .motion_syntax import (BLOCK_GROUP_OFFSET, BLOCK_GROUP_PARAM, BLOCK_GROUPS,
                            BLOCK_LOG2_RANGE, BLOCK_MAX_RADIUS, OFFSET_MAX_BITS, PREFIX_CONTEXTS)
from .skeleton_model import PARENTS
from .skinning_common import (RATIO_BITS, ROT_BITS, SKIN_COORD_BITS, SKIN_SOFTEN,
                              TRANS_BITS, WEIGHT_BITS)

Vec = tuple[int, int, int]


def _dot(a: Vec, b: Vec) -> int:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def ref_segment_dist2(v: Vec, p: Vec, j: Vec) -> int:
    """Squared distance from v to segment p-j, floored where it needs a division."""
    e = _sub(j, p)
    length2 = _dot(e, e)
    vp = _sub(v, p)
    s = _dot(vp, e)
    if length2 == 0 or s <= 0:
        return _dot(vp, vp)
    if s >= length2:
        vj = _sub(v, j)
        return _dot(vj, vj)
    return (_dot(vp, vp) * length2 - s * s) // length2


def ref_skinning_weights(voxels, joints, depth: int, k: int) -> tuple[list, list]:
    """Per voxel: list of k bone indices and list of k weights (nearest bone first)."""
    shift = max(0, depth - SKIN_COORD_BITS)
    js = [tuple(int(c) >> shift for c in jt) for jt in joints]
    segments = [(js[0], js[0])] + [(js[PARENTS[b]], js[b]) for b in range(1, len(js))]
    all_bones, all_weights = [], []
    for vox in voxels:
        v = tuple(int(c) >> shift for c in vox)
        dists = [(ref_segment_dist2(v, p, j), b) for b, (p, j) in enumerate(segments)]
        nearest = sorted(dists)[:k]
        d0 = nearest[0][0] + SKIN_SOFTEN
        raw = []
        for d, _ in nearest:
            r = (d0 * 2 ** RATIO_BITS) // (d + SKIN_SOFTEN)
            raw.append((r * r) // 2 ** RATIO_BITS)
        total = sum(raw)
        w = [0] + [(x * 2 ** WEIGHT_BITS) // total for x in raw[1:]]
        w[0] = 2 ** WEIGHT_BITS - sum(w)
        all_bones.append([b for _, b in nearest])
        all_weights.append(w)
    return all_bones, all_weights


def _rdiv(a: int, b: int) -> int:
    """Round a/b to the nearest integer, halves upward (b > 0)."""
    q, r = divmod(a, b)
    return q + 1 if 2 * r >= b else q


def ref_rotation_matrix(w: int, x: int, y: int, z: int) -> list[list[int]]:
    n = w * w + x * x + y * y + z * z
    m = [[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
         [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
         [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]]
    return [[_rdiv(e * 2 ** ROT_BITS, n) for e in row] for row in m]


def ref_skin_voxels(voxels, bones, weights, transforms, joints) -> list[Vec]:
    """x' = round(sum_k w_k (R_k (x - c_k) + c_k + t_k)) with the fixed-point R_k."""
    mats = []
    for b, t in enumerate(transforms):
        rot = ref_rotation_matrix(*(int(c) for c in t[:4]))
        c = [int(v) for v in joints[0 if b == 0 else PARENTS[b]]]
        off = [c[r] * 2 ** ROT_BITS - sum(rot[r][i] * c[i] for i in range(3))
               + int(t[4 + r]) * 2 ** (ROT_BITS - TRANS_BITS) for r in range(3)]
        mats.append((rot, off))
    scale = 2 ** (ROT_BITS + WEIGHT_BITS)
    out = []
    for vox, bs, ws in zip(voxels, bones, weights):
        x = [int(c) for c in vox]
        acc = [0, 0, 0]
        for b, w in zip(bs, ws):
            rot, off = mats[int(b)]
            for r in range(3):
                acc[r] += int(w) * (sum(rot[r][i] * x[i] for i in range(3)) + off[r])
        out.append(tuple(_rdiv(a, scale) for a in acc))
    return out


def ref_morton(v: Vec, depth: int) -> int:
    code = 0
    for bit in range(depth - 1, -1, -1):
        for c in v:
            code = (code << 1) | ((int(c) >> bit) & 1)
    return code


def ref_voxelise(points, colours, depth: int) -> tuple[list[Vec], list[Vec] | None]:
    cells: dict[Vec, list] = {}
    for i, p in enumerate(points):
        v = tuple(int(c) for c in p)
        if all(0 <= c < 2 ** depth for c in v):
            cells.setdefault(v, []).append(i)
    order = sorted(cells, key=lambda v: ref_morton(v, depth))
    if colours is None:
        return order, None
    merged = []
    for v in order:
        idx = cells[v]
        n = len(idx)
        merged.append(tuple((sum(int(colours[i][ch]) for i in idx) + n // 2) // n
                            for ch in range(3)))
    return order, merged


def ref_split_blend(voxels, bones, weights, rot, off, b: int) -> tuple[list, list]:
    """Blend accumulators without bone b, and bone b's weight, per voxel (motion_search)."""
    accs, wbs = [], []
    for vox, bs, ws in zip(voxels, bones, weights):
        x = [int(c) for c in vox]
        acc, wb = [0, 0, 0], 0
        for bone, w in zip(bs, ws):
            bone, w = int(bone), int(w)
            if bone == b:
                wb += w
                continue
            for r in range(3):
                acc[r] += w * (sum(int(rot[bone][r][i]) * x[i] for i in range(3))
                               + int(off[bone][r]))
        accs.append(acc)
        wbs.append(wb)
    return accs, wbs


def ref_bone_score(voxels, accs, wbs, rot_b, off_b, depth: int, target: set) -> int:
    """|cells| − 2 |cells in target| of the voxels moved with bone b's affine (motion_search)."""
    scale = 2 ** (ROT_BITS + WEIGHT_BITS)
    cells = set()
    for vox, acc, wb in zip(voxels, accs, wbs):
        x = [int(c) for c in vox]
        p = tuple(_rdiv(acc[r] + wb * (sum(int(rot_b[r][i]) * x[i] for i in range(3))
                                        + int(off_b[r])), scale) for r in range(3))
        if all(0 <= c < 2 ** depth for c in p):
            cells.add(p)
    return len(cells) - 2 * len(cells & target)


def ref_read_block_motion(data: bytes, n_blocks: int) -> tuple[int, int, list, str | None]:
    """block_motion() of a prediction with n_blocks blocks: (block_log2, radius, offsets,
    problem), problem None or the first rule the payload breaks, checked in the order of
    docs/motion-prediction.md §6.1 (the count limit is the caller's)."""
    dec, model = RefDecoder(bytes(data)), RefModel(BLOCK_GROUPS * PREFIX_CONTEXTS)
    params = [dec.uint(model, BLOCK_GROUP_PARAM * PREFIX_CONTEXTS, PREFIX_CONTEXTS, 5)
              for _ in range(2)]
    if min(params) < 0:
        return 0, 0, [], "integer too long"
    log2, radius = params
    if not (BLOCK_LOG2_RANGE[0] <= log2 <= BLOCK_LOG2_RANGE[1]
            and 1 <= radius <= BLOCK_MAX_RADIUS):
        return log2, radius, [], "parameters out of range"
    offsets = []
    for _ in range(n_blocks):
        block = []
        for a in range(3):
            u = dec.uint(model, BLOCK_GROUP_OFFSET[a] * PREFIX_CONTEXTS, PREFIX_CONTEXTS,
                         OFFSET_MAX_BITS)
            if u < 0:
                return log2, radius, offsets, "integer too long"
            v = (u >> 1) if u % 2 == 0 else -((u + 1) >> 1)
            if abs(v) > radius:
                return log2, radius, offsets, "offset beyond the radius"
            block.append(v)
        offsets.append(block)
        if dec.overrun > OVERRUN_SLACK:
            break
    if dec.overrun > OVERRUN_SLACK:
        return log2, radius, offsets, "truncated"
    return log2, radius, offsets, None

"""Key-skeleton and bone-motion syntax (docs/motion-prediction.md): writer and reader side by
side, field for field. Decoder side: numpy + numba only.

Both payloads are one range-coded stream (pccodec/entropy) of adaptive Exp-Golomb integers;
the container gives their byte length. Readers check every value against its legal range and
raise CorruptStreamError on anything else, so hostile bytes never reach the skinning kernels.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy import rangecoder as rc
from ..entropy.model_common import OVERRUN_SLACK
from ..errors import CorruptStreamError, LimitExceededError
from .skeleton_model import NUM_BONES, NUM_JOINTS, PARENTS
from .skinning_common import (MOTION_MAX_DEPTH, QUAT_ONE, TRANSFORM_FIELDS, derived_w,
                              identity_transforms, transform_problem)

PREFIX_CONTEXTS = 24               # Exp-Golomb prefix contexts per context group

# Context groups of the key skeleton: the root joint's coordinates, then one group per axis
# for the other joints' offsets from their parent.
SKEL_GROUP_ROOT = 0
SKEL_GROUP_OFFSET = (1, 2, 3)
SKEL_GROUPS = 4
SKEL_MAX_BITS = MOTION_MAX_DEPTH + 1

# Context groups of the bone motion: one per transform field (w, x, y, z, tx, ty, tz).
MOTION_GROUPS = TRANSFORM_FIELDS
MOTION_MAX_BITS = 29               # zigzag of a translation residual is below 2^28
# TOOL_MOTION_STEPS: one more group, for the two step shifts that open the payload.
MOTION_GROUP_STEPS = TRANSFORM_FIELDS
MOTION_STEPS_GROUPS = TRANSFORM_FIELDS + 1
MOTION_SHIFT_MAX = 10              # steps up to 2^10 (a quaternion step of 1/16)
MOTION_SHIFT_MAX_BITS = 4          # Exp-Golomb prefix limit of a shift


class _Writer:
    """Adaptive Exp-Golomb integers into one range-coded payload."""

    def __init__(self, n_groups: int) -> None:
        self.values: list[tuple[int, int]] = []
        self.n_groups = n_groups

    def uint(self, group: int, value: int) -> None:
        self.values.append((group, value))

    def sint(self, group: int, value: int) -> None:
        self.values.append((group, int(rc.zigzag(value))))

    def finish(self) -> bytes:
        size = 64 + 8 * len(self.values)
        while True:
            st = rc.new_encoder_state()
            buf = np.zeros(size, dtype=np.uint8)
            model = rc.new_model(self.n_groups * PREFIX_CONTEXTS)
            for group, value in self.values:
                rc.enc_uint(st, buf, model, group * PREFIX_CONTEXTS, PREFIX_CONTEXTS, value)
            need = int(rc.enc_finish(st, buf))
            if need <= size:
                return bytes(buf[:need])
            size = need


class _Reader:
    """The matching reader; a prefix longer than max_bits or an overrun is CorruptStreamError."""

    def __init__(self, data: bytes, n_groups: int, what: str) -> None:
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise CorruptStreamError(f"{what}: payload must be bytes")
        self.data = np.frombuffer(bytes(data), dtype=np.uint8)
        self.st = rc.dec_init(self.data, 0, self.data.shape[0])
        self.model = rc.new_model(n_groups * PREFIX_CONTEXTS)
        self.what = what

    def uint(self, group: int, max_bits: int) -> int:
        v = int(rc.dec_uint(self.st, self.data, self.model, group * PREFIX_CONTEXTS,
                            PREFIX_CONTEXTS, max_bits))
        if v < 0:
            raise CorruptStreamError(f"{self.what}: integer longer than {max_bits} bits")
        return v

    def sint(self, group: int, max_bits: int) -> int:
        return int(rc.unzigzag(self.uint(group, max_bits)))

    def done(self) -> None:
        over = int(self.st[rc.D_OVER])
        if over > OVERRUN_SLACK:
            raise CorruptStreamError(f"{self.what}: payload truncated "
                                     f"(read {over} bytes past its end)")


def write_key_skeleton(joints_q: np.ndarray) -> bytes:
    """key_skeleton(): joint 0 as unsigned grid coordinates, every other joint as the signed
    offset from its parent joint, per axis."""
    j = np.asarray(joints_q, dtype=np.int64)
    if j.shape != (NUM_JOINTS, 3) or j.min() < 0 or j.max() >= (1 << MOTION_MAX_DEPTH):
        raise ValueError(f"key joints must be {NUM_JOINTS}×3 non-negative grid coordinates")
    w = _Writer(SKEL_GROUPS)
    for a in range(3):
        w.uint(SKEL_GROUP_ROOT, int(j[0, a]))
    for n in range(1, NUM_JOINTS):
        for a in range(3):
            w.sint(SKEL_GROUP_OFFSET[a], int(j[n, a] - j[PARENTS[n], a]))
    return w.finish()


def read_key_skeleton(data: bytes, depth: int = MOTION_MAX_DEPTH) -> np.ndarray:
    """Inverse of write_key_skeleton: joints (int64 20×3); each must lie on the 2^depth grid."""
    r = _Reader(data, SKEL_GROUPS, "key_skeleton")
    lim = 1 << depth
    j = np.zeros((NUM_JOINTS, 3), dtype=np.int64)
    for a in range(3):
        j[0, a] = r.uint(SKEL_GROUP_ROOT, SKEL_MAX_BITS)
    for n in range(1, NUM_JOINTS):
        for a in range(3):
            j[n, a] = j[PARENTS[n], a] + r.sint(SKEL_GROUP_OFFSET[a], SKEL_MAX_BITS + 1)
    r.done()
    bad = np.argwhere((j < 0) | (j >= lim))
    if bad.size:
        n, a = bad[0]
        raise CorruptStreamError(f"key_skeleton: joint {n} axis {a} = {j[n, a]} is off the "
                                 f"2^{depth} grid")
    return j


def _check_previous(previous_q: np.ndarray | None) -> np.ndarray:
    if previous_q is None:
        return identity_transforms()
    problem = transform_problem(previous_q)
    if problem:
        raise ValueError(f"previous bone motion: {problem}")
    return np.asarray(previous_q, dtype=np.int64)


def write_bone_motion(transforms_q: np.ndarray, previous_q: np.ndarray | None,
                      steps: tuple[int, int] | None = None) -> bytes:
    """bone_motion(): per bone, per field (w, x, y, z, tx, ty, tz), the signed difference from
    the previous predicted frame of the GOP (from the identity in the first one).

    With `steps` = (rot_shift, trans_shift) (TOOL_MOTION_STEPS), the shifts come first; x, y,
    z and t are coded in steps of 2^rot_shift and 2^trans_shift, and w as its difference from
    the w the reader derives from x, y, z (derived_w)."""
    problem = transform_problem(transforms_q)
    if problem:
        raise ValueError(f"bone motion: {problem}")
    t = np.asarray(transforms_q, dtype=np.int64)
    prev = _check_previous(previous_q)
    if steps is None:
        w = _Writer(MOTION_GROUPS)
        for b in range(NUM_BONES):
            for f in range(TRANSFORM_FIELDS):
                w.sint(f, int(t[b, f] - prev[b, f]))
        return w.finish()
    rs, ts = steps
    d = t - prev
    if not (0 <= rs <= MOTION_SHIFT_MAX and 0 <= ts <= MOTION_SHIFT_MAX):
        raise ValueError(f"motion steps must lie in 0..{MOTION_SHIFT_MAX}")
    if np.any(d[:, 1:4] % (1 << rs)) or np.any(d[:, 4:] % (1 << ts)):
        raise ValueError("bone motion is off its steps' lattice")
    w = _Writer(MOTION_STEPS_GROUPS)
    w.uint(MOTION_GROUP_STEPS, rs)
    w.uint(MOTION_GROUP_STEPS, ts)
    for b in range(NUM_BONES):
        for f in (1, 2, 3):
            w.sint(f, int(d[b, f]) >> rs)
        w.sint(0, int(t[b, 0]) - derived_w(*t[b, 1:4].tolist()))
        for f in (4, 5, 6):
            w.sint(f, int(d[b, f]) >> ts)
    return w.finish()


def read_bone_motion(data: bytes, previous_q: np.ndarray | None, steps: bool = False
                     ) -> np.ndarray:
    """Inverse of write_bone_motion: transforms (int64 NUM_BONES×7), range-checked. `steps`:
    the stream sets TOOL_MOTION_STEPS."""
    prev = _check_previous(previous_q)
    t = np.zeros((NUM_BONES, TRANSFORM_FIELDS), dtype=np.int64)
    if not steps:
        r = _Reader(data, MOTION_GROUPS, "bone_motion")
        for b in range(NUM_BONES):
            for f in range(TRANSFORM_FIELDS):
                t[b, f] = prev[b, f] + r.sint(f, MOTION_MAX_BITS)
    else:
        r = _Reader(data, MOTION_STEPS_GROUPS, "bone_motion")
        rs = r.uint(MOTION_GROUP_STEPS, MOTION_SHIFT_MAX_BITS)
        ts = r.uint(MOTION_GROUP_STEPS, MOTION_SHIFT_MAX_BITS)
        if rs > MOTION_SHIFT_MAX or ts > MOTION_SHIFT_MAX:
            raise CorruptStreamError(f"bone_motion: steps ({rs}, {ts}) beyond "
                                     f"{MOTION_SHIFT_MAX}")
        for b in range(NUM_BONES):
            for f in (1, 2, 3):
                t[b, f] = prev[b, f] + (r.sint(f, MOTION_MAX_BITS) << rs)
            if np.any(np.abs(t[b, 1:4]) > QUAT_ONE):      # before squaring them
                raise CorruptStreamError("bone_motion: quaternion component beyond QUAT_ONE")
            t[b, 0] = derived_w(*t[b, 1:4].tolist()) + r.sint(0, MOTION_MAX_BITS)
            for f in (4, 5, 6):
                t[b, f] = prev[b, f] + (r.sint(f, MOTION_MAX_BITS) << ts)
    r.done()
    problem = transform_problem(t)
    if problem:
        raise CorruptStreamError(f"bone_motion: {problem}")
    return t


# --- block_motion() (chunk BLKM of a predicted frame, TOOL_BLOCK_MOTION) ---------------------
BLOCK_GROUP_PARAM = 0              # block_log2, radius
BLOCK_GROUP_OFFSET = (1, 2, 3)     # one group per axis of the blocks' offsets
BLOCK_GROUPS = 4
BLOCK_LOG2_RANGE = (2, 8)          # blocks of 4³ to 256³ voxels
BLOCK_MAX_RADIUS = 15
MAX_MOTION_BLOCKS = 1 << 16        # format limit: a prediction with more blocks cannot be coded
OFFSET_MAX_BITS = 6                # Exp-Golomb prefix limit of an offset (zigzag ≤ 30)
_OFFSET_TOO_LONG = 1
_OFFSET_BEYOND_RADIUS = 2


def write_block_motion(offsets: np.ndarray, block_log2: int, radius: int) -> bytes:
    """block_motion(): block_log2 and radius, then each block's offset (dx, dy, dz), blocks in
    increasing Morton order of their cells (docs/motion-prediction.md §6.1). All-zero
    offsets are written as the empty payload."""
    o = np.asarray(offsets, dtype=np.int64).reshape(-1, 3)
    if not o.any():
        return b""
    lo, hi = BLOCK_LOG2_RANGE
    if not (lo <= block_log2 <= hi and 1 <= radius <= BLOCK_MAX_RADIUS
            and len(o) <= MAX_MOTION_BLOCKS and np.abs(o).max() <= radius):
        raise ValueError("block motion out of the format's ranges")
    w = _Writer(BLOCK_GROUPS)
    w.uint(BLOCK_GROUP_PARAM, block_log2)
    w.uint(BLOCK_GROUP_PARAM, radius)
    for k in range(len(o)):
        for a in range(3):
            w.sint(BLOCK_GROUP_OFFSET[a], int(o[k, a]))
    return w.finish()


def read_block_motion(data: bytes, count_blocks) -> tuple[int, np.ndarray]:
    """Inverse of write_block_motion: (block_log2, offsets int64 n×3). `count_blocks(log2)` gives
    the number of blocks the prediction has at that block size. Empty payload: (0, 0×3)."""
    if len(data) == 0:
        return 0, np.zeros((0, 3), dtype=np.int64)
    r = _Reader(data, BLOCK_GROUPS, "block_motion")
    block_log2 = r.uint(BLOCK_GROUP_PARAM, 5)
    radius = r.uint(BLOCK_GROUP_PARAM, 5)
    lo, hi = BLOCK_LOG2_RANGE
    if not lo <= block_log2 <= hi or not 1 <= radius <= BLOCK_MAX_RADIUS:
        raise CorruptStreamError(f"block_motion: block_log2 {block_log2} / radius {radius} out "
                                 f"of range ({lo}..{hi} / 1..{BLOCK_MAX_RADIUS})")
    n = int(count_blocks(block_log2))
    if n > MAX_MOTION_BLOCKS:
        raise LimitExceededError(f"block_motion: the prediction has {n} blocks of "
                                 f"2^{block_log2} voxels, more than {MAX_MOTION_BLOCKS}")
    o, status, k, v = _read_block_offsets(r.st, r.data, r.model, n, radius)
    if status == _OFFSET_TOO_LONG:
        raise CorruptStreamError(f"block_motion: integer longer than {OFFSET_MAX_BITS} bits")
    if status == _OFFSET_BEYOND_RADIUS:
        raise CorruptStreamError(f"block_motion: block {k} offset {v} exceeds the "
                                 f"radius {radius}")
    r.done()
    return block_log2, o


@njit(cache=True, nogil=True)
def _read_block_offsets(st, data, model, n, radius):
    """The offsets part of read_block_motion, in one kernel (a Python loop cost ~50 ms per
    loot frame). Returns (offsets, status, block, value): status 0, or _OFFSET_TOO_LONG, or
    _OFFSET_BEYOND_RADIUS for `value` in `block`. A truncated payload stops after the block
    where the overrun passes OVERRUN_SLACK; the caller's done() reports it."""
    o = np.zeros((n, 3), dtype=np.int64)
    for k in range(n):
        for a in range(3):
            u = rc.dec_uint(st, data, model, BLOCK_GROUP_OFFSET[a] * PREFIX_CONTEXTS,
                            PREFIX_CONTEXTS, OFFSET_MAX_BITS)
            if u < 0:
                return o, _OFFSET_TOO_LONG, k, 0
            v = rc.unzigzag(u)
            if abs(v) > radius:
                return o, _OFFSET_BEYOND_RADIUS, k, v
            o[k, a] = v
        if st[rc.D_OVER] > OVERRUN_SLACK:
            break
    return o, 0, n, 0

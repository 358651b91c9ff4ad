"""Octree geometry coding: what encoder and decoder share (docs/geometry-coding.md).

Traversal, hashing of a level's nodes, the child-level neighbour window and the context index
formulas live here, once, so both sides derive identical contexts. Everything is integer.

Canonical order: Morton order with x the most significant interleaved bit, then y, then z. A
node's children are visited in child index order i = (dx << 2) | (dy << 1) | dz, which is the
same order, so every level's node list is in Morton order without sorting.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..entropy.mixer import apm_refine, mix, mix_update, new_apm, new_mixer, stretch
from ..entropy.model_common import PROB_MAX, PROB_MIN
from ..entropy.rangecoder import model_update, new_model
from ..errors import CorruptStreamError, InputError, LimitExceededError
from ..intrinsics import HAS_FAST_PEXT, pext64
from ..morton import spread3

MAX_DEPTH = 24            # coordinates fit int32; hash keys mix x, y, z separately
MAX_POINTS = 1 << 26      # decoder limit on num_points (~67 M)

# Header byte of the payload.
FLAG_PREDICTED = 1        # contexts also see a prediction (must match the caller's argument)
FLAG_FRESH = 2            # start from a fresh state although the container carries one (1.5)
FLAGS_KNOWN = FLAG_PREDICTED | FLAG_FRESH

# --- child-level neighbour window -----------------------------------------------------------
# Around the node being coded, a 4x4x4 window of child-level cells: window coordinate
# u = child coordinate - (2 * node coordinate - 1), so u in 0..3 along each axis and the node's
# own children sit at u in {1, 2}. Cell (u, v, w) is bit u*16 + v*4 + w of a uint64 mask.


def _win_bit(u: int, v: int, w: int) -> int:
    return u * 16 + v * 4 + w


def _make_contrib() -> np.ndarray:
    """CONTRIB[o, occ]: window cells covered by the occupied children `occ` of the parent-level
    neighbour at offset o = (a+1)*9 + (b+1)*3 + (c+1), a, b, c in {-1, 0, 1}."""
    t = np.zeros((27, 256), dtype=np.uint64)
    for a in (-1, 0, 1):
        for b in (-1, 0, 1):
            for c in (-1, 0, 1):
                o = (a + 1) * 9 + (b + 1) * 3 + (c + 1)
                for occ in range(256):
                    m = 0
                    for ch in range(8):
                        if not (occ >> ch) & 1:
                            continue
                        dx, dy, dz = ch >> 2, (ch >> 1) & 1, ch & 1
                        u, v, w = 2 * a + dx + 1, 2 * b + dy + 1, 2 * c + dz + 1
                        if 0 <= u < 4 and 0 <= v < 4 and 0 <= w < 4:
                            m |= 1 << _win_bit(u, v, w)
                    t[o, occ] = m
    return t


def _make_child_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """OWN[i]: window bit of child i; CH_PO[i, o], CH_Q[i, o]: for the child-level neighbour
    of child i at offset o, the parent-level offset index holding it and its child index there;
    FACE[i], EDGE[i]: window masks of child i's 6 face and 12 edge neighbours."""
    own = np.zeros(8, dtype=np.uint64)
    face = np.zeros(8, dtype=np.uint64)
    edge = np.zeros(8, dtype=np.uint64)
    ch_po = np.zeros((8, 27), dtype=np.int64)
    ch_q = np.zeros((8, 27), dtype=np.int64)
    for ch in range(8):
        d = (ch >> 2, (ch >> 1) & 1, ch & 1)
        own[ch] = 1 << _win_bit(d[0] + 1, d[1] + 1, d[2] + 1)
        for o in range(27):
            off = (o // 9 - 1, (o // 3) % 3 - 1, o % 3 - 1)
            t = [d[ax] + off[ax] for ax in range(3)]          # -1..2 on the child grid
            po = [(t[ax] >> 1) + 1 for ax in range(3)]        # 0..2 parent offset + 1
            ch_po[ch, o] = po[0] * 9 + po[1] * 3 + po[2]
            ch_q[ch, o] = ((t[0] & 1) << 2) | ((t[1] & 1) << 1) | (t[2] & 1)
            wb = np.uint64(1 << _win_bit(t[0] + 1, t[1] + 1, t[2] + 1))
            if sum(map(abs, off)) == 1:
                face[ch] |= wb
            elif sum(map(abs, off)) == 2:
                edge[ch] |= wb
    return own, face, edge, ch_po, ch_q


def _make_sibling_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SIB_CUBE[c, i]: cube bit of sibling i seen from child c; SIB_FACE / SIB_EDGE[c, i]: 1
    when sibling i is a face / edge neighbour of child c."""
    cube = np.zeros((8, 8), dtype=np.uint64)
    face = np.zeros((8, 8), dtype=np.int64)
    edge = np.zeros((8, 8), dtype=np.int64)
    for c in range(8):
        for i in range(8):
            d = [(i >> (2 - ax) & 1) - (c >> (2 - ax) & 1) for ax in range(3)]
            cube[c, i] = 1 << (9 * (d[0] + 1) + 3 * (d[1] + 1) + (d[2] + 1))
            face[c, i] = sum(map(abs, d)) == 1
            edge[c, i] = sum(map(abs, d)) == 2
    return cube, face, edge


CONTRIB = _make_contrib()
OWN, FACE, EDGE, CH_PO, CH_Q = _make_child_tables()
SELF_CELLS = CONTRIB[13, 255]
SIB_CUBE, SIB_FACE, SIB_EDGE = _make_sibling_tables()
POPCOUNT8 = np.array([bin(v).count("1") for v in range(256)], dtype=np.int64)
# RANK[occ, q]: how many of the children flagged in occ come before child q.
RANK = np.array([[bin(v & ((1 << q) - 1)).count("1") for q in range(8)] for v in range(256)],
                dtype=np.int64)

# --- contexts and mixing ------------------------------------------------------------------
# Each coded child bit is predicted by several context models whose probabilities a logistic
# mixer combines (pccodec.entropy.mixer). All models live in one model array, one region each:
#   A  exact ternary pattern of the 18 face + edge cells (empty / occupied / unknown), hashed
#   B  binary pattern of the 26 cells, "maybe occupied" (occupied or unknown), hashed
#   C  counts: known-occupied and unknown faces, known-occupied and unknown edges
#   D  known-occupied pattern of the 26 cells and the unknown faces, hashed
#   E  which of the node's 26 parent-level neighbours exist, the siblings coded so far and the
#      face counts, hashed: the coarser surface shape that the child-level window cannot see
#   P  (with a prediction only) face counts and the predicted occupancy around the child
# Cube bit of offset (a, b, c) in {-1, 0, 1}^3 is 9(a+1) + 3(b+1) + (c+1).
def _cube_mask(keep) -> int:
    return sum(1 << (9 * (a + 1) + 3 * (b + 1) + (c + 1))
               for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)
               if keep(abs(a) + abs(b) + abs(c)))


MASK18 = _cube_mask(lambda d: d in (1, 2))
MASK26 = _cube_mask(lambda d: d >= 1)
MASK_FACES = _cube_mask(lambda d: d == 1)
MASK_EDGES = _cube_mask(lambda d: d == 2)
N_BANDS = 3                         # band = min(depth - 1 - level, 2): last, second-last, others
HASH_BITS = 20                      # models A, B and D: 2^20 contexts each
E_BITS = 22                         # model E: 2^22 contexts (it gains from every extra bit)
HASH_MUL = 0x9E3779B97F4A7C15       # Fibonacci hashing: key * HASH_MUL mod 2^64, top bits
SIZE_C = 8 * 7 * 7 * 13 * 13 * N_BANDS
N_PRED_STATES = 70                  # 35 * predicted child + 5 * min(predicted faces, 6)
                                    # + min(predicted edges, 4)
SIZE_P = 7 * 7 * N_BANDS * N_PRED_STATES
BASE_A = 0
BASE_B = BASE_A + (1 << HASH_BITS)
BASE_C = BASE_B + (1 << HASH_BITS)
BASE_D = BASE_C + SIZE_C
BASE_P = BASE_D + (1 << HASH_BITS)
BASE_E = BASE_P + SIZE_P
N_CONTEXTS = BASE_E + (1 << E_BITS)
N_INPUTS_INTRA = 5                  # A, B, C, D, E
N_INPUTS_PRED = 6                   # A, B, C, D, E, P
# Mixer weight set: 4 min(kf, 3) + min(uf, 3), +16 if the prediction says occupied, plus
# N_SEL_BASE * (confidence of model A's row: min(bit length of its use count, 7)).
N_SEL_BASE = 32
N_MIX_SETS = 8 * N_SEL_BASE
CONFIDENCE = np.array([N_SEL_BASE * min(c.bit_length(), 7) for c in range(256)], dtype=np.int64)
N_MIX_INPUTS = 2 * N_INPUTS_PRED + 1   # fast and slow estimate of each model, and a bias
N_APM = SIZE_C // 3                      # APM context: (mixer set mod 32) * 8 + child


class GeometryState:
    """What the geometry coder learns while it codes (§1.7): the model rows, the mixer weights
    and the APM. A payload starts from a fresh state, or with TOOL_CONTEXT_CARRY from a copy
    of the state its reference frame's payload ended with; coding updates it in place."""

    __slots__ = ("model", "weights", "apm")

    def __init__(self, model: np.ndarray | None = None, weights: np.ndarray | None = None,
                 apm: np.ndarray | None = None) -> None:
        self.model = new_model(N_CONTEXTS) if model is None else model
        self.weights = new_mixer(N_MIX_SETS, N_MIX_INPUTS) if weights is None else weights
        self.apm = new_apm(N_APM) if apm is None else apm

    def copy(self) -> "GeometryState":
        return GeometryState(self.model.copy(), self.weights.copy(), self.apm.copy())

    def reset(self) -> None:
        """Back to a fresh state, in place (a payload with FLAG_FRESH)."""
        fresh = GeometryState()
        self.model[:], self.weights[:], self.apm[:] = fresh.model, fresh.weights, fresh.apm


def hash_index(key: int, bits: int = HASH_BITS) -> int:
    return ((key * HASH_MUL) & 0xFFFFFFFFFFFFFFFF) >> (64 - bits)


def pred_state(child_predicted: bool, faces: int, edges: int) -> int:
    return 35 * int(child_predicted) + 5 * min(faces, 6) + min(edges, 4)


def contexts(k27: int, u27: int, n27: int, sib: int, child: int, band: int, pstate: int | None
             ) -> tuple[list[int], int]:
    """Plain-Python form of the context indices and mixer set for one child bit, from its
    known-occupied (k27) and unknown (u27) cube masks, the parent-level neighbour mask (n27)
    and the siblings coded so far (sib); pstate is None without a prediction."""
    def pattern(mask: int) -> int:
        return ((k27 & mask) << 27) | (u27 & mask)
    kf, uf = bin(k27 & MASK_FACES).count("1"), bin(u27 & MASK_FACES).count("1")
    ke, ue = bin(k27 & MASK_EDGES).count("1"), bin(u27 & MASK_EDGES).count("1")
    ctx = [BASE_A + hash_index((pattern(MASK18) * 8 + child) * N_BANDS + band),
           BASE_B + hash_index((((k27 | u27) & MASK26) * 8 + child) * N_BANDS + band),
           BASE_C + ((((child * 7 + kf) * 7 + uf) * 13 + ke) * 13 + ue) * N_BANDS + band,
           BASE_D + hash_index(((((k27 & MASK26) << 27) | (u27 & MASK_FACES)) * 8 + child)
                               * N_BANDS + band),
           BASE_E + hash_index(((((n27 & MASK26) << 8 | sib) * 49 + kf * 7 + uf) * 8 + child)
                               * N_BANDS + band, E_BITS)]
    sel = 4 * min(kf, 3) + min(uf, 3)
    if pstate is not None:
        ctx.append(BASE_P + ((kf * 7 + uf) * N_BANDS + band) * N_PRED_STATES + pstate)
        sel += 16 if pstate >= 35 else 0
    return ctx, sel


# --- per-level node hash ---------------------------------------------------------------------
@njit(cache=True, inline="always")
def hash_slot(x, y, z, mask):
    h = (x * np.int64(-7046029254386353131)) ^ (y * np.int64(-4658895280553007687)) \
        ^ (z * np.int64(7640891576956012809))
    h ^= h >> 29
    return h & mask


@njit(cache=True, nogil=True)
def hash_build(nx, ny, nz):
    """Open-addressing table (linear probing) of node indices keyed by coordinates."""
    n = nx.shape[0]
    size = 16
    while size < 2 * n:
        size <<= 1
    mask = size - 1
    table = np.full(size, -1, dtype=np.int32)
    for j in range(n):
        s = hash_slot(nx[j], ny[j], nz[j], mask)
        while table[s] >= 0:
            s = (s + 1) & mask
        table[s] = j
    return table


@njit(cache=True, inline="always")
def hash_find(table, nx, ny, nz, x, y, z):
    mask = table.shape[0] - 1
    s = hash_slot(x, y, z, mask)
    while True:
        k = table[s]
        if k < 0:
            return -1
        if nx[k] == x and ny[k] == y and nz[k] == z:
            return k
        s = (s + 1) & mask


@njit(cache=True, inline="always")
def popcount64(m):
    m = m - ((m >> np.uint64(1)) & np.uint64(0x5555555555555555))
    m = (m & np.uint64(0x3333333333333333)) + ((m >> np.uint64(2)) & np.uint64(0x3333333333333333))
    m = (m + (m >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return np.int64((m * np.uint64(0x0101010101010101)) >> np.uint64(56))


ROOT_NEIGHBOURS = np.full((1, 27), -1, dtype=np.int32)
ROOT_NEIGHBOURS[0, 13] = 0


@njit(cache=True, nogil=True)
def expand_level(nx, ny, nz, nbr, occ):
    """Children of a level's nodes (Morton order): coordinates and neighbour lists.

    nbr[j, o] is the index of node j's neighbour at offset o = 9(a+1) + 3(b+1) + (c+1), or -1
    (nbr[j, 13] = j). A child's neighbour is a child of its parent's neighbour, so no search.
    """
    n = nx.shape[0]
    start = np.empty(n, np.int64)
    count = 0
    for j in range(n):
        start[j] = count
        count += POPCOUNT8[occ[j]]
    cx = np.empty(count, np.int64)
    cy = np.empty(count, np.int64)
    cz = np.empty(count, np.int64)
    cnbr = np.empty((count, 27), np.int32)
    nocc = np.zeros(27, np.int64)
    nstart = np.zeros(27, np.int64)
    m = 0
    for j in range(n):
        o8 = occ[j]
        for o in range(27):           # gather the 27 neighbours once, not once per child
            k = nbr[j, o]
            nocc[o] = occ[k] if k >= 0 else 0
            nstart[o] = start[k] if k >= 0 else 0
        for i in range(8):
            if not (o8 >> i) & 1:
                continue
            cx[m] = 2 * nx[j] + (i >> 2)
            cy[m] = 2 * ny[j] + ((i >> 1) & 1)
            cz[m] = 2 * nz[j] + (i & 1)
            for o in range(27):
                po = CH_PO[i, o]
                q = CH_Q[i, o]
                if (nocc[po] >> q) & 1:
                    cnbr[m, o] = nstart[po] + RANK[nocc[po], q]
                else:
                    cnbr[m, o] = -1
            m += 1
    return cx, cy, cz, cnbr


@njit(cache=True, nogil=True)
def child_voxels(nx, ny, nz, occ):
    """The occupied children of a level's nodes as an M x 3 array (Morton order): the decoder's
    output, made directly rather than through per-axis arrays."""
    count = 0
    for j in range(nx.shape[0]):
        count += POPCOUNT8[occ[j]]
    v = np.empty((count, 3), np.int64)
    m = 0
    for j in range(nx.shape[0]):
        o8 = occ[j]
        for i in range(8):
            if (o8 >> i) & 1:
                v[m, 0] = 2 * nx[j] + (i >> 2)
                v[m, 1] = 2 * ny[j] + ((i >> 1) & 1)
                v[m, 2] = 2 * nz[j] + (i & 1)
                m += 1
    return v


@njit(cache=True, inline="always")
def node_window(nbr, occ, j):
    """Child-level window of node j: (K1, U, N27) masks. K1 = cells known occupied (children of
    parent-level neighbours coded before j); U = cells whose parent is occupied but that are
    not coded yet (neighbours after j, and j's own children). Other cells are known empty.
    N27 = cube bits of the node's existing parent-level neighbours (bit 13 clear)."""
    k1, u, n27, _ = node_window_split(nbr, occ, j, -1)
    return k1, u, n27


@njit(cache=True, inline="always")
def node_window_split(nbr, occ, j, prev):
    """node_window of node j with node `prev` (< j) left out of K1, for a decoder that has
    not finished `prev` yet: returns (K1 without it, U, N27, prev's offset o or -1). The full
    K1 is K1 | CONTRIB[o, occ[prev]]."""
    k1 = np.uint64(0)
    u = SELF_CELLS
    n27 = np.uint64(0)
    op = -1
    for o in range(27):
        k = nbr[j, o]
        if k < 0 or o == 13:
            continue
        n27 |= np.uint64(1) << np.uint64(o)
        if k == prev:
            op = o
        elif k < j:
            k1 |= CONTRIB[o, occ[k]]
        else:
            u |= CONTRIB[o, 255]
    return k1, u, n27, op


@njit(cache=True, inline="always")
def pred_window(ptable, px, py, pz, pocc, x, y, z):
    """Child-level window of predicted occupancy around the node at (x, y, z)."""
    m = np.uint64(0)
    o = 0
    for a in range(-1, 2):
        for b in range(-1, 2):
            for c in range(-1, 2):
                k = hash_find(ptable, px, py, pz, x + a, y + b, z + c)
                if k >= 0:
                    m |= CONTRIB[o, pocc[k]]
                o += 1
    return m


@njit(cache=True, nogil=True)
def pred_windows_hashed(px, py, pz, pocc, nx, ny, nz):
    """pred_window of every node (nx, ny, nz) of a level, given the prediction's nodes at that
    level (px, py, pz, pocc), through a hash table of the prediction's nodes."""
    table = hash_build(px, py, pz)
    n = nx.shape[0]
    pm = np.zeros(n, np.uint64)
    for j in range(n):
        pm[j] = pred_window(table, px, py, pz, pocc, nx[j], ny[j], nz[j])
    return pm


DENSE_MAX_CELLS = 1 << 25       # 32 MiB of occupancy bytes at most


@njit(cache=True, nogil=True)
def pred_windows(px, py, pz, pocc, nx, ny, nz):
    """pred_windows_hashed, the same masks, done before the level is coded (the prediction is
    known, so the lookups are independent and overlap in memory). When the prediction's
    bounding box is small enough its occupancy bytes go in a dense grid: a node's 27 cells are
    then 9 short runs in memory that the next nodes mostly share, instead of 27 scattered
    hash probes."""
    kp = px.shape[0]
    if kp == 0:
        return np.zeros(nx.shape[0], np.uint64)
    x0, x1 = px.min(), px.max()
    y0, y1 = py.min(), py.max()
    z0, z1 = pz.min(), pz.max()
    sx, sy, sz = x1 - x0 + 1, y1 - y0 + 1, z1 - z0 + 1
    if sx * sy * sz > DENSE_MAX_CELLS:
        return pred_windows_hashed(px, py, pz, pocc, nx, ny, nz)
    grid = np.zeros(sx * sy * sz, np.uint8)        # 0 = no node (a node has a child)
    for k in range(kp):
        grid[((px[k] - x0) * sy + (py[k] - y0)) * sz + (pz[k] - z0)] = pocc[k]
    n = nx.shape[0]
    pm = np.zeros(n, np.uint64)
    for j in range(n):
        m = np.uint64(0)
        o = 0
        for a in range(-1, 2):
            x = nx[j] + a - x0
            for b in range(-1, 2):
                y = ny[j] + b - y0
                for c in range(-1, 2):
                    z = nz[j] + c - z0
                    if 0 <= x < sx and 0 <= y < sy and 0 <= z < sz:
                        v = grid[(x * sy + y) * sz + z]
                        if v != 0:
                            m |= CONTRIB[o, v]
                    o += 1
        pm[j] = m
    return pm


@njit(cache=True, inline="always")
def _cube_rows(m, child):
    """The 3x3x3 cube of window mask m centred on child `child`, as 27 bits (cube order)."""
    a = m >> np.uint64((child >> 2) * 16 + ((child >> 1) & 1) * 4 + (child & 1))
    r = np.uint64(0)
    seven = np.uint64(7)
    for row in range(9):
        r |= ((a >> np.uint64((row // 3) * 16 + (row % 3) * 4)) & seven) << np.uint64(3 * row)
    return r


CUBE_CELLS = sum(1 << _win_bit(u, v, w) for u in range(3) for v in range(3) for w in range(3))


@njit(cache=True, inline="always")
def _cube_pext(m, child):
    """_cube_rows in one instruction: the cube's cells, in window bit order, are cube order."""
    a = m >> np.uint64((child >> 2) * 16 + ((child >> 1) & 1) * 4 + (child & 1))
    return pext64(a, np.uint64(CUBE_CELLS))


_cube27 = _cube_pext if HAS_FAST_PEXT else _cube_rows


@njit(cache=True, inline="always")
def _hash(key):
    return np.int64((key * np.uint64(HASH_MUL)) >> np.uint64(64 - HASH_BITS))


@njit(cache=True, inline="always")
def _hash_e(key):
    return np.int64((key * np.uint64(HASH_MUL)) >> np.uint64(64 - E_BITS))


@njit(cache=True, inline="always")
def child_cubes(k1, u, child):
    """The known-occupied and unknown 3x3x3 cubes around child `child` and their face and edge
    counts (kf, uf, ke, ue)."""
    return (_cube27(k1, child), _cube27(u, child), popcount64(k1 & FACE[child]),
            popcount64(u & FACE[child]), popcount64(k1 & EDGE[child]),
            popcount64(u & EDGE[child]))


@njit(cache=True, inline="always")
def cube_contexts(kc, uc, kf, uf, ke, ue, n27, sib, pm, child, band, use_pred, ctx):
    """Fill ctx with the model contexts of child `child` from its cubes and counts; return the
    mixer weight set (docs: "Contexts")."""
    m18 = np.uint64(MASK18)
    m26 = np.uint64(MASK26)
    tail = np.uint64(8) * np.uint64(N_BANDS)
    low = np.uint64(child * N_BANDS + band)
    ctx[0] = BASE_A + _hash((((kc & m18) << np.uint64(27)) | (uc & m18)) * tail + low)
    ctx[1] = BASE_B + _hash(((kc | uc) & m26) * tail + low)
    ctx[4] = BASE_E + _hash_e((((n27 << np.uint64(8)) | np.uint64(sib)) * np.uint64(49)
                               + np.uint64(kf * 7 + uf)) * tail + low)
    ctx[2] = BASE_C + ((((child * 7 + kf) * 7 + uf) * 13 + ke) * 13 + ue) * N_BANDS + band
    ctx[3] = BASE_D + _hash((((kc & m26) << np.uint64(27)) | (uc & np.uint64(MASK_FACES))) * tail
                            + low)
    sel = 4 * min(kf, 3) + min(uf, 3)
    if use_pred:
        pstate = min(popcount64(pm & FACE[child]), 6) * 5 + min(popcount64(pm & EDGE[child]), 4)
        if pm & OWN[child]:
            pstate += 35
            sel += 16
        ctx[5] = BASE_P + ((kf * 7 + uf) * N_BANDS + band) * N_PRED_STATES + pstate
    return sel


@njit(cache=True, inline="always")
def child_contexts(k1, u, n27, sib, pm, child, band, use_pred, ctx):
    """Fill ctx with the model contexts of child `child` from the window masks; return the
    mixer weight set."""
    kc, uc, kf, uf, ke, ue = child_cubes(k1, u, child)
    return cube_contexts(kc, uc, kf, uf, ke, ue, n27, sib, pm, child, band, use_pred, ctx)


@njit(cache=True, inline="always")
def sibling_contexts(k1, u, n27, sib, pm, child, band, use_pred, ctx0, ctx1):
    """Contexts of child `child` for both values of the sibling coded just before it (child - 1):
    ctx0 if it is empty, ctx1 if occupied; returns both mixer sets. A decoder uses them to fetch
    the next bit's model rows before the current bit is known. k1, u, sib exclude that sibling."""
    prev = child - 1
    kc, uc, kf, uf, ke, ue = child_cubes(k1, u, child)
    sel0 = cube_contexts(kc, uc, kf, uf, ke, ue, n27, sib, pm, child, band, use_pred, ctx0)
    sel1 = cube_contexts(kc | SIB_CUBE[child, prev], uc, kf + SIB_FACE[child, prev], uf,
                         ke + SIB_EDGE[child, prev], ue, n27, sib | (1 << prev), pm, child, band,
                         use_pred, ctx1)
    return sel0, sel1


@njit(cache=True, inline="always")
def predict(model, weights, ctx, sel, s, n):
    """Mixed 12-bit probability that the child is occupied and the weight set used; fills s
    with the stretched inputs."""
    for m in range(n):
        s[2 * m] = stretch(model[ctx[m], 0])
        s[2 * m + 1] = stretch(model[ctx[m], 1])
    s[2 * n] = 256
    sel += CONFIDENCE[model[ctx[0], 2]]  # confidence of model A's row
    return mix(weights, sel, s, 2 * n + 1), sel


@njit(cache=True, inline="always")
def apm_context(ctx):
    return (ctx[2] - BASE_C) // N_BANDS


@njit(cache=True, inline="always")
def refine(apm, actx, p12):
    """Final 16-bit probability: 1/4 mixer, 3/4 its APM refinement; and the APM knot."""
    pa, knot = apm_refine(apm, actx, p12)
    p = (p12 * 16 + 3 * pa) >> 2
    if p < PROB_MIN:
        p = PROB_MIN
    elif p > PROB_MAX:
        p = PROB_MAX
    return p, knot


@njit(cache=True, inline="always")
def learn(model, weights, ctx, sel, s, n, p12, bit):
    for m in range(n):
        model_update(model, ctx[m], bit)
    mix_update(weights, sel, s, 2 * n + 1, p12, bit)


@njit(cache=True, nogil=True)
def parent_level(cx, cy, cz):
    """The nodes one level up from Morton-ordered nodes (cx, cy, cz), with their child
    occupancy bytes (bit i = child i). Duplicate children merge."""
    n = cx.shape[0]
    px = np.empty(n, np.int64)
    py = np.empty(n, np.int64)
    pz = np.empty(n, np.int64)
    occ = np.zeros(n, np.uint8)
    m = -1
    for t in range(n):
        x, y, z = cx[t] >> 1, cy[t] >> 1, cz[t] >> 1
        if m < 0 or x != px[m] or y != py[m] or z != pz[m]:
            m += 1
            px[m] = x
            py[m] = y
            pz[m] = z
        occ[m] |= np.uint8(1 << (((cx[t] & 1) << 2) | ((cy[t] & 1) << 1) | (cz[t] & 1)))
    m += 1
    return px[:m].copy(), py[:m].copy(), pz[:m].copy(), occ[:m].copy()


@njit(cache=True, nogil=True)
def _morton_keys(v, lo, hi):
    """Morton keys of coordinate bits lo..hi-1 (hi - lo <= 21)."""
    n = v.shape[0]
    k = np.zeros(n, np.int64)
    mask = (1 << (hi - lo)) - 1
    for t in range(n):
        k[t] = ((spread3((v[t, 0] >> lo) & mask) << 2) | (spread3((v[t, 1] >> lo) & mask) << 1)
                | spread3((v[t, 2] >> lo) & mask))
    return k


def morton_order(v: np.ndarray, depth: int) -> np.ndarray:
    """Stable permutation putting integer voxels v (N x 3, in [0, 2^depth)) in Morton order."""
    v = np.ascontiguousarray(v, dtype=np.int64)
    if depth <= 21:
        return np.argsort(_morton_keys(v, 0, depth), kind="stable")
    return np.lexsort((_morton_keys(v, 0, 12), _morton_keys(v, 12, depth)))


def build_levels(v_sorted: np.ndarray, depth: int) -> list:
    """Levels 0..depth-1 of the octree of Morton-ordered voxels: (x, y, z, occ) per level."""
    levels = [None] * depth
    cx = np.ascontiguousarray(v_sorted[:, 0], dtype=np.int64)
    cy = np.ascontiguousarray(v_sorted[:, 1], dtype=np.int64)
    cz = np.ascontiguousarray(v_sorted[:, 2], dtype=np.int64)
    for level in range(depth - 1, -1, -1):
        cx, cy, cz, occ = parent_level(cx, cy, cz)
        levels[level] = (cx, cy, cz, occ)
    return levels


@njit(cache=True, nogil=True)
def _in_grid(p, depth):
    """Which voxels lie in [0, 2^depth)^3, and whether they all do."""
    side = 1 << depth
    keep = np.ones(p.shape[0], np.bool_)
    every = True
    for t in range(p.shape[0]):
        if not (0 <= p[t, 0] < side and 0 <= p[t, 1] < side and 0 <= p[t, 2] < side):
            keep[t] = False
            every = False
    return keep, every


def prediction_levels(prediction: np.ndarray | None, depth: int) -> list | None:
    """Octree levels of a prediction voxel set; voxels outside the grid are dropped."""
    if prediction is None:
        return None
    p = np.asarray(prediction)
    if p.size == 0:
        p = np.zeros((0, 3), dtype=np.int64)
    if p.ndim != 2 or p.shape[1] != 3 or not np.issubdtype(p.dtype, np.integer):
        raise InputError(f"prediction must be K x 3 integer voxels, got {p.dtype} {p.shape}")
    p = np.ascontiguousarray(p, dtype=np.int64)
    keep, every = _in_grid(p, depth)
    if not every:
        p = p[keep]
    if p.shape[0] == 0:
        return [(np.zeros(0, np.int64),) * 3 + (np.zeros(0, np.uint8),)] * depth
    if depth <= 21:
        keys = _morton_keys(p, 0, depth)
        if keys.shape[0] > 1 and not np.all(keys[1:] >= keys[:-1]):   # predictions come sorted
            p = p[np.argsort(keys, kind="stable")]
        return build_levels(p, depth)
    return build_levels(p[morton_order(p, depth)], depth)


def check_geometry_size(depth: int, num_points: int, max_depth: int | None) -> int:
    """The limits every geometry decoder checks before reading a payload; returns the level
    decoding stops at (`max_depth`, or the full depth)."""
    if not 0 <= depth <= MAX_DEPTH:
        raise LimitExceededError(f"geometry depth {depth} outside 0..{MAX_DEPTH}")
    if not 0 <= num_points <= MAX_POINTS:
        raise LimitExceededError(f"geometry point count {num_points} outside 0..{MAX_POINTS}")
    if num_points > 8 ** depth:
        raise CorruptStreamError(f"{num_points} points cannot fit a depth-{depth} grid")
    stop = depth if max_depth is None else max_depth
    if not 0 <= stop <= depth:
        raise LimitExceededError(f"max_depth {max_depth} outside 0..{depth}")
    return stop

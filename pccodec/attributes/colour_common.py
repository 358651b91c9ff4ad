"""Rules shared by the colour encoder and decoder (docs/colour-coding.md is the normative text).

Everything the decoder computes to form a prediction lives here and is integer arithmetic with a
fixed order: the Morton order, the YCoCg-R transform, the causal neighbour search, the predictor
weights, the context formulas and the quantiser. Changing any of it changes the bitstream.
"""
from __future__ import annotations

import threading

import numpy as np
from numba import njit, prange

from ..bitstream import ids
from ..entropy.mixer import mix, mix_update, new_mixer, stretch, to_p16  # noqa: F401 (to_p16: kernels)
from ..entropy.rangecoder import model_p1, model_update
from ..errors import CorruptStreamError, InputError
from ..morton import morton_codes

# --- Payload header (docs/colour-coding.md §2) ----------------------------------------------
PAYLOAD_VERSION = 1
HEADER_SIZE = 10                  # version, method, qp, qp_chroma, ref_mode, reserved (u8 each),
                                  # n_points (u32 LE)
METHOD_PREDICTIVE = 0             # lossless: neighbour prediction + residual coding
METHOD_RAHT = 1                   # lossy: fixed-point RAHT + quantised coefficients
METHOD_RAHT_LOD = 2               # lossy, v1.1: RAHT whose finest levels may carry no coefficients
METHOD_RAHT_MIX = 3               # lossy, v1.2: method 2 with mixed zero-flag probabilities
# The first stream minor version (bitstream.md §2.1) in which each method is legal.
METHOD_MIN_MINOR = {METHOD_PREDICTIVE: ids.MINOR_BASE, METHOD_RAHT: ids.MINOR_BASE,
                    METHOD_RAHT_LOD: ids.MINOR_COLOUR_RAHT_LOD,
                    METHOD_RAHT_MIX: ids.MINOR_COLOUR_RAHT_MIX}
LOD_FIELDS_SIZE = 2               # methods 2, 3: skip_luma, skip_chroma (u8 each) after the header
REF_NONE = 0                      # intra: no reference colours
REF_DIRECT = 1                    # code colour - reference
REF_DPCM = 2                      # code colour - reference, predicted from neighbours' residuals
MAX_QP = 63
MAX_DEPTH = 21                    # Morton codes of a 2^21 grid fit in 63 bits

# --- Neighbour search and prediction (§4) ---------------------------------------------------
K_NEIGHBOURS = 4                  # predict from up to this many nearest causal voxels
SEARCH_RADIUS = 2                 # Chebyshev radius of the search window
BLOCK_BITS = 4                    # the search walks 16×16×16 blocks (Morton code >> 12)
# Predictor weight by squared distance: about 144 / d^4, i.e. close voxels dominate (measured:
# the JPEG noise in the loot colours is spatially correlated, so the nearest voxel predicts best).
WEIGHT_BY_D2 = np.array([0, 144, 36, 16, 9, 5, 4, 2, 2, 1, 1, 1, 1], dtype=np.int64)

# --- Residual contexts (§5) -----------------------------------------------------------------
N_ACT = 10                        # activity classes from the neighbours' residual magnitudes
N_CROSS = 6                       # classes of the already-coded channels' residual magnitudes
N_CTX_Y = N_ACT
# Bit lengths capped at the class counts, by table: ACT_CLASS[v] = min(bitlen(v), N_ACT - 1) and
# CROSS_CLASS[v] = min(bitlen(v), N_CROSS - 1); larger v take the last entry (same class).
ACT_CLASS = np.array([min(v.bit_length(), N_ACT - 1) for v in range(1 << (N_ACT - 1))],
                     dtype=np.int64)
CROSS_CLASS = np.array([min(v.bit_length(), N_CROSS - 1) for v in range(1 << (N_CROSS - 1))],
                       dtype=np.int64)
N_CTX_C = N_ACT * N_CROSS
N_CTX = N_CTX_Y + 2 * N_CTX_C     # per binarisation step: Y, Co, Cg
UNARY_BINS = 14                   # magnitude bins coded in unary with their own contexts
EG_PREFIX_CTX = 12
MAX_RESIDUAL_BITS = 12            # Exp-Golomb tail of a magnitude: at most 12 prefix bits
# Model array layout: one int32 model with these regions.
CTX_ZERO = 0
CTX_SIGN = CTX_ZERO + N_CTX
CTX_MAG = CTX_SIGN + 3
CTX_EG = CTX_MAG + N_CTX * UNARY_BINS
N_MODEL_DPCM = CTX_EG + 3 * EG_PREFIX_CTX
# Legal range of a decoded Y/Co/Cg value (residual modes double the intra range).
VALUE_LIMIT = 1024


def check_voxels(voxels: np.ndarray, depth: int) -> np.ndarray:
    """Validate N×3 voxel coordinates on a 2^depth grid; returns them as int64."""
    if not isinstance(depth, (int, np.integer)) or not 1 <= depth <= MAX_DEPTH:
        raise InputError(f"colour: depth must be 1..{MAX_DEPTH}, got {depth!r}")
    v = np.asarray(voxels)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"colour: voxels must be N×3, got shape {v.shape}")
    if v.shape[0] and not np.issubdtype(v.dtype, np.integer):
        raise InputError(f"colour: voxels must be integers, got {v.dtype}")
    v = v.astype(np.int64, copy=False)
    if v.size and (v.min() < 0 or v.max() >= (1 << depth)):
        raise InputError(f"colour: voxel coordinates outside the 2^{depth} grid")
    return v


def decode_order(voxels: np.ndarray, depth: int) -> tuple[np.ndarray | None, np.ndarray]:
    """(order, codes): `voxels[order]` is in Morton order (order is None when the voxels already
    are, as the geometry decoder gives them); codes are their Morton codes, sorted.

    Raises InputError on a repeated voxel: colours are coded once per occupied voxel.
    """
    codes = morton_codes(voxels)
    increasing = bool(np.all(codes[1:] > codes[:-1]))
    if increasing:
        return None, codes
    order = np.argsort(codes, kind="stable")
    codes = codes[order]
    if codes.shape[0] > 1 and np.any(codes[1:] == codes[:-1]):
        raise InputError("colour: repeated voxel (merge duplicate points before colour coding)")
    return order, codes


def in_decode_order(a: np.ndarray, order: np.ndarray | None) -> np.ndarray:
    """Rows of `a` (given in the voxels' order) in decode order."""
    return a if order is None else a[order]


def from_decode_order(a: np.ndarray, order: np.ndarray | None) -> np.ndarray:
    """Inverse of in_decode_order."""
    if order is None:
        return a
    out = np.empty_like(a)
    out[order] = a
    return out


# --- YCoCg-R (§3): a reversible integer colour transform ------------------------------------
def rgb_to_ycocg(rgb: np.ndarray) -> np.ndarray:
    """N×3 RGB → N×3 int32 (Y 0..255, Co and Cg −255..255), exactly invertible."""
    c = np.asarray(rgb, dtype=np.int32)
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    co = r - b
    t = b + (co >> 1)
    cg = g - t
    y = t + (cg >> 1)
    return np.stack([y, co, cg], axis=1)


# --- Causal neighbour search (§4) -----------------------------------------------------------
@njit(cache=True, nogil=True)
def _morton3(x, y, z, nbits):
    code = np.int64(0)
    for b in range(nbits):
        code |= ((((x >> b) & 1) << (3 * b + 2)) | (((y >> b) & 1) << (3 * b + 1))
                 | (((z >> b) & 1) << (3 * b)))
    return code


@njit(cache=True, nogil=True)
def _find_block(bcodes, hi, key):
    """Index of `key` in the sorted bcodes[0:hi], or -1."""
    lo = 0
    while lo < hi:
        mid = (lo + hi) >> 1
        if bcodes[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < bcodes.shape[0] and bcodes[lo] == key:
        return lo
    return -1


def _window_offsets() -> tuple[np.ndarray, np.ndarray]:
    """The search window's offsets sorted by squared distance, as linear steps in the block's
    local map (side WINDOW) and their squared distances."""
    r = SEARCH_RADIUS
    offs = np.array([(a, b, c) for a in range(-r, r + 1) for b in range(-r, r + 1)
                     for c in range(-r, r + 1) if (a, b, c) != (0, 0, 0)], dtype=np.int64)
    d2 = (offs ** 2).sum(axis=1)
    o = np.argsort(d2, kind="stable")
    offs, d2 = offs[o], d2[o]
    return (offs[:, 0] * WINDOW + offs[:, 1]) * WINDOW + offs[:, 2], d2


WINDOW = (1 << BLOCK_BITS) + 2 * SEARCH_RADIUS
OFF_LIN, OFF_D2 = _window_offsets()


@njit(cache=True, nogil=True)
def _blocks(codes):
    """First voxel index of each BLOCK_BITS block (and n at the end) and the blocks' codes."""
    n = codes.shape[0]
    shift = 3 * BLOCK_BITS
    nblk = 1
    for i in range(1, n):
        if (codes[i] >> shift) != (codes[i - 1] >> shift):
            nblk += 1
    starts = np.empty(nblk + 1, dtype=np.int64)
    bcodes = np.empty(nblk, dtype=np.int64)
    j = 0
    starts[0] = 0
    bcodes[0] = codes[0] >> shift
    for i in range(1, n):
        if (codes[i] >> shift) != (codes[i - 1] >> shift):
            j += 1
            starts[j] = i
            bcodes[j] = codes[i] >> shift
    starts[nblk] = n
    return starts, bcodes


@njit(cache=True, nogil=True)
def _search_blocks(coords, starts, bcodes, depth, off_lin, off_d2, j0, j1, nb, nd):
    """Neighbours of the voxels of blocks j0..j1-1 (rows of nb, nd that no other call writes)."""
    k = K_NEIGHBOURS
    bbits = depth - BLOCK_BITS if depth > BLOCK_BITS else 0
    lim = np.int64(1) << bbits
    w = WINDOW
    # Local map of the window around the current block: entry a holds voxel slot[a] when
    # stamp[a] == current block (stamps spare clearing the map for every block).
    stamp = np.full(w * w * w, -1, dtype=np.int64)
    slot = np.zeros(w * w * w, dtype=np.int64)
    bd = np.empty(k, dtype=np.int64)
    bi = np.empty(k, dtype=np.int64)
    n_off = off_lin.shape[0]
    for j in range(j0, j1):
        s = starts[j]
        bx = coords[s, 0] >> BLOCK_BITS
        by = coords[s, 1] >> BLOCK_BITS
        bz = coords[s, 2] >> BLOCK_BITS
        x0 = (bx << BLOCK_BITS) - SEARCH_RADIUS
        y0 = (by << BLOCK_BITS) - SEARCH_RADIUS
        z0 = (bz << BLOCK_BITS) - SEARCH_RADIUS
        for t in range(27):
            cx = bx + t // 9 - 1
            cy = by + (t // 3) % 3 - 1
            cz = bz + t % 3 - 1
            if cx < 0 or cy < 0 or cz < 0 or cx >= lim or cy >= lim or cz >= lim:
                continue
            key = _morton3(cx, cy, cz, bbits)
            if key > bcodes[j]:               # later blocks hold no earlier voxel
                continue
            b = _find_block(bcodes, j + 1, key)
            if b < 0:
                continue
            for q in range(starts[b], starts[b + 1]):
                lx = coords[q, 0] - x0
                ly = coords[q, 1] - y0
                lz = coords[q, 2] - z0
                if lx < 0 or ly < 0 or lz < 0 or lx >= w or ly >= w or lz >= w:
                    continue
                a = (lx * w + ly) * w + lz
                stamp[a] = j
                slot[a] = q
        for i in range(s, starts[j + 1]):
            centre = ((coords[i, 0] - x0) * w + (coords[i, 1] - y0)) * w + (coords[i, 2] - z0)
            m = 0
            for u in range(n_off):
                d2 = off_d2[u]
                if m == k and d2 > bd[k - 1]:
                    break                     # offsets come nearest first: the list is final
                a = centre + off_lin[u]
                if stamp[a] != j:
                    continue
                q = slot[a]
                if q >= i:
                    continue
                if m == k and bd[k - 1] == d2 and bi[k - 1] > q:
                    continue
                # insert: by d2 ascending, then index descending; the last entry drops off
                p = m if m < k else k - 1
                while p > 0 and (bd[p - 1] > d2 or (bd[p - 1] == d2 and bi[p - 1] < q)):
                    bd[p] = bd[p - 1]
                    bi[p] = bi[p - 1]
                    p -= 1
                bd[p] = d2
                bi[p] = q
                if m < k:
                    m += 1
            for r in range(m):
                nb[i, r] = bi[r]
                nd[i, r] = bd[r]


# Blocks are searched independently, in chunks spread over the CPU's threads; the result does
# not depend on the split.
N_SEARCH_CHUNKS = 16
_SEARCH_LOCK = threading.Lock()


@njit(cache=True, nogil=True, parallel=True)
def _find_neighbours(coords, codes, depth, off_lin, off_d2):
    n = coords.shape[0]
    nb = np.full((n, K_NEIGHBOURS), -1, dtype=np.int32)
    nd = np.zeros((n, K_NEIGHBOURS), dtype=np.int32)
    if n == 0:
        return nb, nd
    starts, bcodes = _blocks(codes)
    nblk = bcodes.shape[0]
    for c in prange(N_SEARCH_CHUNKS):
        _search_blocks(coords, starts, bcodes, depth, off_lin, off_d2,
                       nblk * c // N_SEARCH_CHUNKS, nblk * (c + 1) // N_SEARCH_CHUNKS, nb, nd)
    return nb, nd


def find_neighbours(coords: np.ndarray, codes: np.ndarray,
                    depth: int) -> tuple[np.ndarray, np.ndarray]:
    """For each voxel (Morton order), its K_NEIGHBOURS nearest earlier voxels within Chebyshev
    distance SEARCH_RADIUS, nearest first; ties go to the later (more recently decoded) voxel.

    Returns (nb int32 N×K, d2 int32 N×K); unused slots hold nb = -1, d2 = 0.
    """
    # One search at a time: it already uses every core, and numba's workqueue threading
    # layer aborts when two threads launch parallel kernels at once (frame threads).
    with _SEARCH_LOCK:
        return _find_neighbours(np.ascontiguousarray(coords, dtype=np.int64), codes, depth,
                                OFF_LIN, OFF_D2)


# --- Prediction and contexts of the predictive (lossless) method (§5) -----------------------
@njit(cache=True, inline="always")
def _bitlen(v):
    n = 0
    while v > 0:
        v >>= 1
        n += 1
    return n


@njit(cache=True, inline="always")
def gather_neighbours(nb, nd, i, qs, ws):
    """Copy voxel i's neighbours and their weights into qs, ws; returns (count, weight sum)."""
    m = 0
    wsum = 0
    for r in range(nb.shape[1]):
        q = nb[i, r]
        if q < 0:
            break
        qs[m] = q
        ws[m] = WEIGHT_BY_D2[nd[i, r]]
        wsum += ws[m]
        m += 1
    return m, wsum


@njit(cache=True, inline="always")
def predict(val, qs, ws, m, wsum, ch, fallback):
    """Weighted mean of the neighbours' values of channel ch, rounded half up (floor division)."""
    if m == 0:
        return fallback
    s = 0
    for t in range(m):
        s += ws[t] * val[qs[t], ch]
    return (s + (wsum >> 1)) // wsum


@njit(cache=True, inline="always")
def activity_class(absres, qs, m, ch):
    """Class 0..N_ACT-1 of the neighbours' mean |residual| in channel ch (2 × mean, bit length)."""
    if m == 0:
        return N_ACT - 1
    s = 0
    for t in range(m):
        s += absres[qs[t], ch]
    return ACT_CLASS[min((2 * s) // m, ACT_CLASS.shape[0] - 1)]


@njit(cache=True, inline="always")
def residual_context(act, cross, ch):
    """Context index of channel ch from its activity class and the earlier channels' |residual|."""
    if ch == 0:
        return act
    c = CROSS_CLASS[min(cross, CROSS_CLASS.shape[0] - 1)]
    return N_CTX_Y + (ch - 1) * N_CTX_C + act * N_CROSS + c


def read_header(payload: bytes, n_points: int,
                minor: int = ids.VERSION_MINOR) -> tuple[int, int, int, int]:
    """Parse and check the payload header of a stream of minor version `minor`; returns
    (method, qp, qp_chroma, ref_mode)."""
    if len(payload) < HEADER_SIZE:
        raise CorruptStreamError(f"colour payload of {len(payload)} bytes is shorter than its "
                                 f"{HEADER_SIZE}-byte header", chunk="COLR", offset=0)
    version, method, qp, qp_chroma, ref_mode, reserved = payload[:6]
    n = int.from_bytes(payload[6:10], "little")
    if version != PAYLOAD_VERSION:
        raise CorruptStreamError(f"colour payload version {version}, expected {PAYLOAD_VERSION}",
                                 chunk="COLR", offset=0)
    if METHOD_MIN_MINOR.get(method, 256) > minor:
        raise CorruptStreamError(f"colour method {method} unknown in a version 1.{minor} stream",
                                 chunk="COLR", offset=1)
    lossless = method == METHOD_PREDICTIVE
    for off, q in ((2, qp), (3, qp_chroma)):
        if q > MAX_QP or (lossless and q != 0) or (not lossless and q == 0):
            raise CorruptStreamError(f"colour qp {q} not legal with method {method}",
                                     chunk="COLR", offset=off)
    if ref_mode not in (REF_NONE, REF_DIRECT, REF_DPCM) or (not lossless and ref_mode == REF_DPCM):
        raise CorruptStreamError(f"colour reference mode {ref_mode} not legal", chunk="COLR",
                                 offset=4)
    if reserved != 0:
        raise CorruptStreamError("colour header reserved byte is not zero", chunk="COLR",
                                 offset=5)
    if n != n_points:
        raise CorruptStreamError(f"colour payload is for {n} points, geometry has {n_points}",
                                 chunk="COLR", offset=6)
    return method, qp, qp_chroma, ref_mode


METHOD_NAMES = {METHOD_PREDICTIVE: "lossless", METHOD_RAHT: "raht", METHOD_RAHT_LOD: "raht-lod",
                METHOD_RAHT_MIX: "raht-mix"}
REF_NAMES = {REF_NONE: "", REF_DIRECT: " +ref", REF_DPCM: " +ref-dpcm"}


def describe(payload: bytes) -> str:
    """One line on how a colour payload is coded, from its header alone (no decoding), e.g.
    'raht-mix qp 40/52 +ref'; 'unknown' when the header does not parse."""
    if len(payload) < HEADER_SIZE or payload[0] != PAYLOAD_VERSION:
        return "unknown"
    method, qp, qp_chroma, ref_mode = payload[1:5]
    name = METHOD_NAMES.get(method, f"method {method}")
    q = f" qp {qp}/{qp_chroma}" if method != METHOD_PREDICTIVE else ""
    return name + q + REF_NAMES.get(ref_mode, f" ref {ref_mode}")


def write_header(method: int, qp: int, qp_chroma: int, ref_mode: int, n_points: int) -> bytes:
    return bytes([PAYLOAD_VERSION, method, qp, qp_chroma, ref_mode, 0]) \
        + int(n_points).to_bytes(4, "little")


def has_skip_levels(method: int) -> bool:
    return method in (METHOD_RAHT_LOD, METHOD_RAHT_MIX)


def body_start(method: int) -> int:
    """Offset of the range-coded body: after the header, and for methods 2, 3 the level
    fields."""
    return HEADER_SIZE + (LOD_FIELDS_SIZE if has_skip_levels(method) else 0)


def read_skip_levels(payload: bytes, method: int, depth: int) -> tuple[int, int]:
    """(skip_luma, skip_chroma): how many of the finest binary RAHT levels carry no luma /
    chroma coefficients (methods 2, 3; 0, 0 for method 1). Each must be at most 3·depth."""
    if not has_skip_levels(method):
        return 0, 0
    if len(payload) < HEADER_SIZE + LOD_FIELDS_SIZE:
        raise CorruptStreamError("colour payload ends inside its level fields", chunk="COLR",
                                 offset=len(payload))
    skips = payload[HEADER_SIZE], payload[HEADER_SIZE + 1]
    for k, v in enumerate(skips):
        if v > 3 * depth:
            raise CorruptStreamError(f"colour skips {v} RAHT levels, the tree has {3 * depth}",
                                     chunk="COLR", offset=HEADER_SIZE + k)
    return skips[0], skips[1]


def skip_array(skip_luma: int, skip_chroma: int) -> np.ndarray:
    """Per channel (Y, Cb, Cr): levels b below this carry no coefficient."""
    return np.array([skip_luma, skip_chroma, skip_chroma], dtype=np.int64)


# --- Lossy method: fixed-point RAHT (§6) ----------------------------------------------------
FRAC_BITS = 6                     # RAHT means and coefficients carry 6 fraction bits
# BT.709 YCbCr, full range, in 1/4096: the lossy method codes the space the metric measures.
RGB_TO_YUV = np.array([[871, 2929, 296], [-469, -1579, 2048], [2048, -1860, -188]], dtype=np.int64)
YUV_TO_RGB = np.array([[4096, -1, 6450], [4096, -767, -1917], [4096, 7601, 0]], dtype=np.int64)
# qp → quantiser step in 1/64: the step doubles every 6 qp and qp 4 is a step of 1 (as in HEVC).
LEVEL_SCALE = np.array([40, 45, 51, 57, 64, 72], dtype=np.int64)
RATIO_BITS = 16                   # precision of sqrt(w / (w1 w2)) in the per-coefficient step
MEAN_LIMIT = 2048 << FRAC_BITS    # decoded means are clamped to ±this (legal streams stay inside)
COEF_LIMIT = 4096 << FRAC_BITS    # a dequantised coefficient beyond this marks the stream corrupt
MAX_COEF_BITS = 24                # Exp-Golomb prefix limit of a coefficient magnitude
# Coefficient contexts: channel × weight class × parent state × prediction state.
N_WCLASS = 16
N_PSTATE = 3
N_PRSTATE = 3
N_CTX_COEF = 3 * N_WCLASS * N_PSTATE * N_PRSTATE
COEF_UNARY = 6
N_MAG_CTX = 3 * N_WCLASS
RCTX_ZERO = 0
RCTX_ONE = RCTX_ZERO + N_CTX_COEF             # "magnitude is 1" flag
RCTX_MAG = RCTX_ONE + N_CTX_COEF              # unary bins of magnitude − 2
RCTX_EG = RCTX_MAG + N_MAG_CTX * COEF_UNARY
RCTX_SIGN = RCTX_EG + 3 * EG_PREFIX_CTX      # by channel and the prediction's sign
RCTX_DC = RCTX_SIGN + 9
# Method 2 only: zero and one flags of a coefficient whose parent is zero while the previous pair
# of its level is not (nonzero coefficients cluster), by channel × weight class × prediction state.
N_CTX_NB = 3 * N_WCLASS * N_PRSTATE
RCTX_NB_ZERO = RCTX_DC + 3 * 24
RCTX_NB_ONE = RCTX_NB_ZERO + N_CTX_NB
N_MODEL_RAHT = RCTX_NB_ONE + N_CTX_NB
# Method 3 only: the zero flag's probability mixes the method-2 context with four more models
# (pccodec.entropy.mixer), each indexed by what little it sees, so that none dilutes the others:
#   A (luma/chroma, level, curvature class), B (luma/chroma, level, neighbours' parent state,
#   parent state), C (luma/chroma, parent state, previous-pair state, the pair before it),
#   D (luma/chroma, level, prediction class). One weight set per channel × parent state.
N_LEVEL = 63                      # binary RAHT levels of a 21-bit grid
CURV_EDGES = np.array([4, 8, 16, 32, 64], dtype=np.int64)         # 8·|curvature| / step
HPC_EDGES = np.array([2, 4, 8, 12, 16, 24, 32], dtype=np.int64)   # 8·|prediction| / step
N_CURV = CURV_EDGES.shape[0] + 1
N_HPC = HPC_EDGES.shape[0] + 1
RCTX_MIX_A = N_MODEL_RAHT
RCTX_MIX_B = RCTX_MIX_A + 2 * N_LEVEL * N_CURV
RCTX_MIX_C = RCTX_MIX_B + 2 * N_LEVEL * 3 * N_PSTATE
RCTX_MIX_D = RCTX_MIX_C + 2 * N_PSTATE * 2 * 2
# The one flag ("magnitude > 1") mixes its method-2 context with models like A, B and D.
RCTX_ONE_A = RCTX_MIX_D + 2 * N_LEVEL * N_HPC
RCTX_ONE_B = RCTX_ONE_A + 2 * N_LEVEL * N_CURV
RCTX_ONE_D = RCTX_ONE_B + 2 * N_LEVEL * 3 * N_PSTATE
N_MODEL_RAHT_MIX = RCTX_ONE_D + 2 * N_LEVEL * N_HPC
N_MIX_ZERO = 5                    # models of a zero flag
N_MIX_ONE = 4                     # models of a one flag
N_MIX_INPUTS = N_MIX_ZERO + 1     # weights per set (the one flag's mixer uses N_MIX_ONE + 1)
N_MIX_SETS = 3 * N_PSTATE         # zero-flag sets, then as many one-flag sets


def qp_step(qp: int) -> int:
    """Quantiser step of qp in 1/64 units (qp 4 → 64, i.e. 1.0)."""
    return int(LEVEL_SCALE[qp % 6]) << (qp // 6)


def rgb_to_yuv_fixed(rgb: np.ndarray) -> np.ndarray:
    """N×3 RGB → N×3 int64 BT.709 Y, Cb, Cr with FRAC_BITS fraction bits (floor rounding)."""
    c = np.asarray(rgb, dtype=np.int64)
    return (c @ RGB_TO_YUV.T + (1 << (11 - FRAC_BITS))) >> (12 - FRAC_BITS)


def yuv_fixed_to_rgb(yuv: np.ndarray) -> np.ndarray:
    """Inverse of rgb_to_yuv_fixed, rounded and clipped to uint8."""
    c = np.asarray(yuv, dtype=np.int64)
    s = 12 + FRAC_BITS
    return np.clip((c @ YUV_TO_RGB.T + (1 << (s - 1))) >> s, 0, 255).astype(np.uint8)


@njit(cache=True, nogil=True)
def raht_pairs(codes, depth):
    """The merges of the binary RAHT tree over Morton codes, bottom-up.

    Returns (pairs int64 (N-1)×3 of leaf ranges [s, mid) + [mid, e), level_start int64 of length
    3·depth+1: pairs of level b are pairs[level_start[b]:level_start[b+1]]).
    """
    n = codes.shape[0]
    n_pairs = n - 1 if n > 0 else 0
    pairs = np.empty((n_pairs, 3), dtype=np.int64)
    levels = 3 * depth
    level_start = np.zeros(levels + 1, dtype=np.int64)
    starts = np.arange(n).astype(np.int64)
    m = n
    k = 0
    for b in range(levels):
        level_start[b] = k
        if m <= 1:
            continue
        new_m = 0
        p = 0
        while p < m:
            s = starts[p]
            if p + 1 < m and (codes[s] >> (b + 1)) == (codes[starts[p + 1]] >> (b + 1)):
                pairs[k, 0] = s
                pairs[k, 1] = starts[p + 1]
                pairs[k, 2] = starts[p + 2] if p + 2 < m else n
                k += 1
                p += 2
            else:
                p += 1
            starts[new_m] = s
            new_m += 1
        m = new_m
    level_start[levels] = k
    return pairs, level_start


@njit(cache=True, nogil=True)
def isqrt(x):
    """floor(sqrt(x)) for 0 <= x < 2^62, exact (the float guess is corrected in integers)."""
    if x <= 0:
        return np.int64(0)
    r = np.int64(np.sqrt(np.float64(x)))
    while r * r > x:
        r -= 1
    while (r + 1) * (r + 1) <= x:
        r += 1
    return r


@njit(cache=True, inline="always")
def step_ratio(w1, w2):
    """sqrt((w1 + w2) / (w1 w2)) with RATIO_BITS fraction bits (floor)."""
    return isqrt(((w1 + w2) << (2 * RATIO_BITS)) // (w1 * w2))


@njit(cache=True, inline="always")
def coef_step(step, ratio):
    """Step of a coefficient: the qp step scaled by its ratio, rounded, at least 1."""
    s = (step * ratio + (1 << (RATIO_BITS - 1))) >> RATIO_BITS
    return s if s > 0 else np.int64(1)


@njit(cache=True, inline="always")
def coef_context(ch, w, pstate, prstate, near):
    """Zero-flag context from the channel, the node's weight class, the parent's |q| (0, 1, 2+;
    2 at the root) and the prediction state; `near` (method 2: parent zero, previous pair of the
    level nonzero) selects the N_CTX_NB contexts numbered from N_CTX_COEF on."""
    c = _bitlen(w) - 1
    wc = c if c < N_WCLASS else N_WCLASS - 1
    if near:
        return N_CTX_COEF + (ch * N_WCLASS + wc) * N_PRSTATE + prstate
    return ((ch * N_WCLASS + wc) * N_PSTATE + pstate) * N_PRSTATE + prstate


@njit(cache=True, inline="always")
def zero_ctx(ctx):
    """Model index of the zero flag of coefficient context ctx."""
    return RCTX_ZERO + ctx if ctx < N_CTX_COEF else RCTX_NB_ZERO + ctx - N_CTX_COEF


@njit(cache=True, inline="always")
def one_ctx(ctx):
    """Model index of the "magnitude > 1" flag of coefficient context ctx."""
    return RCTX_ONE + ctx if ctx < N_CTX_COEF else RCTX_NB_ONE + ctx - N_CTX_COEF


@njit(cache=True, inline="always")
def near_state(nbstate, pstate, p, ps, aq, ch):
    """Method 2's extra state: the parent's |q| is 0 and the previous pair of the level (ps is
    the level's first) has |q| > 0 in channel ch."""
    return nbstate and pstate == 0 and p > ps and aq[p - 1, ch] > 0


@njit(cache=True, inline="always")
def parent_state(pp, aq, ch):
    """|q| (at most 2) of channel ch in parent pair pp; 2 at the root (pp < 0)."""
    if pp < 0:
        return np.int64(2)
    return aq[pp, ch] if aq[pp, ch] < 2 else np.int64(2)


@njit(cache=True, inline="always")
def prev2_state(p, ps, aq, ch):
    """Method 3: 1 when the pair two before p in its level (ps is the level's first) has |q| > 0
    in channel ch."""
    return 1 if p - 2 >= ps and aq[p - 2, ch] > 0 else 0


@njit(cache=True, inline="always")
def sign_context(ch, hp):
    return RCTX_SIGN + 3 * ch + (0 if hp < 0 else (1 if hp == 0 else 2))


@njit(cache=True, inline="always")
def pred_state(hp, step):
    """0 when the prediction is below half a step, 1 below two steps, else 2."""
    a = hp if hp >= 0 else -hp
    if 2 * a < step:
        return 0
    return 1 if a < 2 * step else 2


@njit(cache=True, inline="always")
def mag_context(ch, w):
    c = _bitlen(w) - 1
    wc = c if c < N_WCLASS else N_WCLASS - 1
    return (ch * N_WCLASS + wc) * COEF_UNARY


# Transform-domain prediction (§6.3): before a node is split along an axis, the difference of
# its halves is predicted from the node's neighbours along that axis at the parent level, as the
# slope of a linear fit: both neighbours (m+ − m−)·PRED_BOTH/8, one neighbour
# (m± − m)·PRED_ONE/8.
PRED_BOTH = 2
PRED_ONE = 2
_AXIS_MASK = 0x4924924924924924   # key bits 2, 5, 8, ...: the split axis in parent-level keys


@njit(cache=True, inline="always")
def _find_node_from(ncodes, m, shift, key, j):
    """Index of the node with parent-level key `key` among the m current nodes, or -1, for a
    key after (greater than that of node j) or before node j: gallops away from j (axis
    neighbours are mostly a few nodes away in Morton order), then bisects."""
    if (ncodes[j] >> shift) < key:
        lo = j + 1
        step = 1
        hi = j + 1
        while hi < m and (ncodes[hi] >> shift) < key:
            lo = hi + 1
            step <<= 1
            hi = j + step
        if hi > m:
            hi = m
    else:
        hi = j
        step = 1
        lo = j - 1
        while lo >= 0 and (ncodes[lo] >> shift) >= key:
            hi = lo
            step <<= 1
            lo = j - step
        lo = lo + 1 if lo >= 0 else 0
    while lo < hi:
        mid = (lo + hi) >> 1
        if (ncodes[mid] >> shift) < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < m and (ncodes[lo] >> shift) == key:
        return lo
    return -1


@njit(cache=True, nogil=True)
def raht_buffers(codes, pairs, features):
    """Working arrays of the top-down RAHT pass, the same for encoder and decoder: parent pair
    of each node, last coded |q| per pair, node starts and codes of the current level, scratch,
    the level's predictions, curvatures and neighbour states (method 3's features: empty
    unless `features`), and the node count (the root node: one when there are voxels)."""
    n = codes.shape[0]
    par = np.full(n, -1, dtype=np.int64)
    aq = np.zeros((pairs.shape[0], 3), dtype=np.int64)
    nodes = np.zeros(n, dtype=np.int64)
    ncodes = np.zeros(n, dtype=np.int64)
    tmp = np.zeros(n, dtype=np.int64)
    hpred = np.zeros((n, 3), dtype=np.int64)
    nf = n if features else 0
    hcurv = np.zeros((nf, 3), dtype=np.int32)    # |curvature| < 2^20 (means are clamped)
    hnst = np.zeros((nf, 3), dtype=np.uint8)
    m = 1 if n > 0 else 0
    if n > 0:
        ncodes[0] = codes[0]
    return par, aq, nodes, ncodes, tmp, hpred, hcurv, hnst, m


@njit(cache=True, nogil=True)
def raht_level_predict(codes, nodes, ncodes, m, b, levels, pairs, ps, pe, mean, hpred, par, aq,
                       hcurv, hnst, features):
    """Predicted coefficients hpred[p - ps] of the pairs ps..pe-1 that split level-(b+1) nodes
    along the axis of Morton bit b, from the means of that level (before any is split). With
    `features` (method 3's contexts) also, per pair and channel: hcurv, the curvature
    |m+ + m− − 2m| along the axis (0 without both neighbours), and hnst, the largest |q| (at
    most 2) of the pairs that made the neighbours."""
    shift = b + 1
    nbits = levels - shift
    full = (np.int64(1) << nbits) - 1
    amask = _AXIS_MASK & full
    other = full & ~amask
    j = 0                             # the node the pair splits (both lists in Morton order)
    for p in range(ps, pe):
        s = pairs[p, 0]
        while nodes[j] != s:
            j += 1
        key = codes[s] >> shift
        kp = (key | other) + 4
        ip = -1
        if (kp >> nbits) == 0:
            ip = _find_node_from(ncodes, m, shift, (kp & amask) | (key & other), j)
        im = -1
        if (key & amask) != 0:
            im = _find_node_from(ncodes, m, shift, (((key & amask) - 4) & amask) | (key & other),
                                 j)
        made_p = par[nodes[ip]] if ip >= 0 else -1
        made_m = par[nodes[im]] if im >= 0 else -1
        for ch in range(3):
            c = mean[s, ch]
            if features:
                st = 0
                if made_p >= 0:
                    st = aq[made_p, ch]
                if made_m >= 0 and aq[made_m, ch] > st:
                    st = aq[made_m, ch]
                hnst[p - ps, ch] = st if st < 2 else 2
                cv = 0
                if ip >= 0 and im >= 0:
                    cv = mean[nodes[ip], ch] + mean[nodes[im], ch] - 2 * c
                hcurv[p - ps, ch] = cv if cv >= 0 else -cv
            if ip >= 0 and im >= 0:
                d = mean[nodes[ip], ch] - mean[nodes[im], ch]
                hpred[p - ps, ch] = (d * PRED_BOTH + 4) >> 3
            elif ip >= 0:
                hpred[p - ps, ch] = ((mean[nodes[ip], ch] - c) * PRED_ONE + 4) >> 3
            elif im >= 0:
                hpred[p - ps, ch] = ((c - mean[nodes[im], ch]) * PRED_ONE + 4) >> 3
            else:
                hpred[p - ps, ch] = 0


@njit(cache=True, nogil=True)
def raht_split_nodes(codes, nodes, ncodes, m, pairs, ps, pe, tmp):
    """The node list after the pairs ps..pe-1 split their nodes (both lists in Morton order)."""
    k = 0
    p = ps
    for i in range(m):
        tmp[k] = nodes[i]
        k += 1
        if p < pe and pairs[p, 0] == nodes[i]:
            tmp[k] = pairs[p, 1]
            k += 1
            p += 1
    for i in range(k):
        nodes[i] = tmp[i]
        ncodes[i] = codes[tmp[i]]
    return k


@njit(cache=True, inline="always")
def raht_synthesis(mean, s, mid, w1, w2, ch, hh):
    """Split the mean at s into its halves at s and mid, given their difference hh (clamped)."""
    w = w1 + w2
    m1 = mean[s, ch] - (w2 * hh + (w >> 1)) // w
    m2 = m1 + hh
    mean[s, ch] = min(max(m1, -MEAN_LIMIT), MEAN_LIMIT)
    mean[mid, ch] = min(max(m2, -MEAN_LIMIT), MEAN_LIMIT)


# --- Method 3: mixed zero and one flags (§6.5) ---------------------------------------------
@njit(cache=True, inline="always")
def _edge_class(v, edges):
    """Number of edges <= v."""
    k = 0
    while k < edges.shape[0] and v >= edges[k]:
        k += 1
    return k


def raht_mixer() -> np.ndarray:
    """Fresh mixer weights of a RAHT payload: the zero flags' sets, then the one flags'."""
    return new_mixer(2 * N_MIX_SETS, N_MIX_INPUTS)


@njit(cache=True, inline="always")
def mix_contexts(zctx, octx, ch, b, curv, nst, pst, near, prev2, hp, step, zc, oc):
    """Fill zc with the five model rows of a coefficient's zero flag and oc with the four of
    its one flag (zctx, octx: their method-2 contexts); return the zero flag's weight set (the
    one flag's is N_MIX_SETS more)."""
    c = 0 if ch == 0 else 1
    a = hp if hp >= 0 else -hp
    lb = c * N_LEVEL + b
    kc = _edge_class((8 * curv) // step, CURV_EDGES)
    kh = _edge_class((8 * a) // step, HPC_EDGES)
    zc[0] = zctx
    zc[1] = RCTX_MIX_A + lb * N_CURV + kc
    zc[2] = RCTX_MIX_B + (lb * 3 + nst) * N_PSTATE + pst
    zc[3] = RCTX_MIX_C + ((c * N_PSTATE + pst) * 2 + near) * 2 + prev2
    zc[4] = RCTX_MIX_D + lb * N_HPC + kh
    oc[0] = octx
    oc[1] = RCTX_ONE_A + lb * N_CURV + kc
    oc[2] = RCTX_ONE_B + (lb * 3 + nst) * N_PSTATE + pst
    oc[3] = RCTX_ONE_D + lb * N_HPC + kh
    return ch * N_PSTATE + pst


@njit(cache=True, inline="always")
def coef_contexts(nbstate, mixmode, pp, p, ps, aq, ch, w, b, hp, step, hcurv, hnst, zc, oc):
    """Context of the coefficient of pair p (parent pair pp, level b starting at pair ps, node
    weight w), channel ch, and its weight set; for method 3 (mixmode) zc and oc get the rows of
    its mixed zero and one flags, from the level's features hcurv, hnst."""
    pst = parent_state(pp, aq, ch)
    near = near_state(nbstate, pst, p, ps, aq, ch)
    ctx = coef_context(ch, w, pst, pred_state(hp, step), near)
    sel = 0
    if mixmode:
        sel = mix_contexts(zero_ctx(ctx), one_ctx(ctx), ch, b, np.int64(hcurv[p - ps, ch]),
                           np.int64(hnst[p - ps, ch]), pst, near, prev2_state(p, ps, aq, ch), hp,
                           step, zc, oc)
    return ctx, sel


@njit(cache=True, inline="always")
def mix_predict(model, weights, ctx, n, sel, s):
    """12-bit mixed probability of a 1 from the n model rows ctx; fills s[0..n] with the
    stretched inputs and the bias."""
    for k in range(n):
        s[k] = stretch(model_p1(model, ctx[k]))
    s[n] = 256
    return mix(weights, sel, s, n + 1)


@njit(cache=True, inline="always")
def mix_learn(model, weights, ctx, n, sel, s, p12, bit):
    for k in range(n):
        model_update(model, ctx[k], bit)
    mix_update(weights, sel, s, n + 1, p12, bit)

"""Rules of the level-sliced octree (docs/fast-profile.md §1-§2) shared by its encoder and
decoder: the bit contexts, the face-neighbour and prediction indices carried from a level to the
next, and the prediction's octree. numpy + numba only."""
from __future__ import annotations

import numpy as np
from numba import njit

N_GEOM_CONTEXTS = 3 * 3 * 4 * 8 * 8 * 8 * 8
LEVEL_SIZE_BYTES = 4                  # level_size[d]: u32 little endian

# POPCOUNT[b], RANK[b, c]: set bits of byte b, and set bits of b below bit c.
POPCOUNT = np.array([bin(b).count("1") for b in range(256)], dtype=np.int64)
RANK = np.array([[bin(b & ((1 << c) - 1)).count("1") for c in range(8)] for b in range(256)],
                dtype=np.int64)


# FACE[a]: the children of a node on its +a face (c & (4 >> a)), which touch the node after it.
FACE = np.array([sum(1 << c for c in range(8) if c & (4 >> a)) for a in range(3)], dtype=np.int64)


def level_class(d: int, depth: int) -> int:
    return 0 if d == depth - 1 else 1 if d == depth - 2 else 2


@njit(cache=True, inline="always")
def bit_context(c, o8, occ, nb, j, lvc, p):
    """Context of bit c of node j's byte (bits below c decoded into o8), §2."""
    lo = 0
    hi = 0
    f = 0
    for a in range(3):
        ba = 4 >> a
        if c & ba:
            lo |= ((o8 >> (c - ba)) & 1) << a
            if nb[j, 2 * a + 1] >= 0:
                hi |= 1 << a
        else:
            m = nb[j, 2 * a]
            if m >= 0:
                lo |= ((np.int64(occ[m]) >> (c + ba)) & 1) << a
                f += POPCOUNT[np.int64(occ[m]) & FACE[a]]
            hi |= 1 << a
    if f > 7:
        f = 7
    n = POPCOUNT[o8]
    if n > 3:
        n = 3
    return (((((p * 3 + lvc) * 4 + n) * 8 + hi) * 8 + lo) * 8 + c) * 8 + f


@njit(cache=True, nogil=True)
def next_level(codes, occ, nb, pidx, pocc, pfirst, n_next, with_nb):
    """Codes, face neighbours (when with_nb) and prediction indices of the next level's nodes
    (§1, §2). pocc/pfirst: this level of the prediction's octree."""
    n = codes.shape[0]
    first = np.empty(n, dtype=np.int64)
    t = 0
    for j in range(n):
        first[j] = t
        t += POPCOUNT[occ[j]]
    ncodes = np.empty(n_next, dtype=np.int64)
    nnb = np.full((n_next if with_nb else 0, 6), -1, dtype=np.int32)
    npidx = np.full(n_next, -1, dtype=np.int32)
    for j in range(n):
        o = np.int64(occ[j])
        pj = pidx[j]
        po = np.int64(pocc[pj]) if pj >= 0 else np.int64(0)
        for c in range(8):
            if not (o >> c) & 1:
                continue
            k = first[j] + RANK[o, c]
            ncodes[k] = codes[j] * 8 + c
            if (po >> c) & 1:
                npidx[k] = pfirst[pj] + RANK[po, c]
            if not with_nb:
                continue
            for a in range(3):
                ba = 4 >> a
                if c & ba:
                    s = c - ba                      # -a: sibling
                    if (o >> s) & 1:
                        nnb[k, 2 * a] = first[j] + RANK[o, s]
                    m = nb[j, 2 * a + 1]            # +a: child c - ba of the +a neighbour
                    if m >= 0 and (np.int64(occ[m]) >> s) & 1:
                        nnb[k, 2 * a + 1] = first[m] + RANK[occ[m], s]
                else:
                    s = c + ba                      # +a: sibling
                    if (o >> s) & 1:
                        nnb[k, 2 * a + 1] = first[j] + RANK[o, s]
                    m = nb[j, 2 * a]                # -a: child c + ba of the -a neighbour
                    if m >= 0 and (np.int64(occ[m]) >> s) & 1:
                        nnb[k, 2 * a] = first[m] + RANK[occ[m], s]
    return ncodes, nnb, npidx


@njit(cache=True, nogil=True)
def octree_levels(codes, depth):
    """The octree of sorted unique Morton codes: (occ, first, start) with level d's occupancy
    bytes occ[start[d]:start[d+1]] and first[i] the index, within level d+1, of node i's first
    child (levels 0 .. depth-1)."""
    sizes = np.zeros(depth + 1, dtype=np.int64)
    sizes[depth] = codes.shape[0]
    level = codes.copy()
    per = []
    for d in range(depth - 1, -1, -1):
        m = level.shape[0]
        up = np.empty(m, dtype=np.int64)
        o = np.zeros(m, dtype=np.uint8)
        k = -1
        for i in range(m):
            p = level[i] >> 3
            if k < 0 or up[k] != p:
                k += 1
                up[k] = p
            o[k] |= np.uint8(1 << (level[i] & 7))
        sizes[d] = k + 1
        per.append(o[:k + 1])
        level = up[:k + 1].copy()
    start = np.zeros(depth + 1, dtype=np.int64)
    for d in range(depth):
        start[d + 1] = start[d] + sizes[d]
    occ = np.empty(start[depth], dtype=np.uint8)
    first = np.empty(start[depth], dtype=np.int32)
    for d in range(depth):
        occ[start[d]:start[d + 1]] = per[depth - 1 - d]
        t = 0
        for i in range(start[d], start[d + 1]):
            first[i] = t
            t += POPCOUNT[occ[i]]
    return occ, first, start

"""pc_error's k-d tree (nanoflann 1.2.3, leaf size 10), for points with more than 30 ties.

When more points of the other cloud tie at a point's nearest distance than pc_error asks nanoflann
for (30 at most), which of them it averages over is the order nanoflann's search meets them in:
a point is kept if it is nearer than the worst kept one when its leaf is reached. That order
follows from the tree: built by `middleSplit_` (the widest axis of the cell, split at its middle,
clamped to the points' range, balanced when the points are equal) and searched depth-first, the
child on the query's side first. This module rebuilds the same tree over the same float32 points
and runs pc_error's query loop (10 neighbours, 5 more while the last ties the first, up to 30) for
the few points that need it; `_reference` functions are the plain-Python transcriptions the tests
compare the kernels with.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

LEAF_SIZE = 10          # pc_error's KDTreeVectorOfVectorsAdaptor(3, cloud, 10)
_EPS = 0.00001          # middleSplit_'s EPS
FIRST_ASK, STEP, MAX_ASK = 10, 5, 30    # findMetric's query sizes


@njit(cache=True, nogil=True)
def build_tree(pts: np.ndarray) -> tuple:
    """nanoflann's buildIndex over float32 points (N×3, N ≥ 1). Returns the index permutation
    `vind`, the nodes (child1, child2 (−1 for a leaf), left, right (leaf ranges in vind),
    divfeat, divlow, divhigh; node 0 is the root), the depth and the root's bbox (3×2 float32).
    Kernel of `build_tree_reference`."""
    n = pts.shape[0]
    vind = np.arange(n)
    cap = 2 * n
    child1 = np.full(cap, -1)
    child2 = np.full(cap, -1)
    left_of = np.zeros(cap, dtype=np.int64)
    right_of = np.zeros(cap, dtype=np.int64)
    divfeat = np.zeros(cap, dtype=np.int64)
    divlow = np.zeros(cap)
    divhigh = np.zeros(cap)
    box = np.zeros((cap, 3, 2), dtype=np.float32)       # a node's bbox once built
    # explicit stack for divideTree's recursion: node, phase, split position, feature, value
    s_node = np.zeros(cap, dtype=np.int64)
    s_phase = np.zeros(cap, dtype=np.int64)
    s_idx = np.zeros(cap, dtype=np.int64)
    s_feat = np.zeros(cap, dtype=np.int64)
    s_cut = np.zeros(cap)
    s_box = np.zeros((cap, 3, 2), dtype=np.float32)     # the bbox handed to the call
    for a in range(3):
        lo, hi = pts[0, a], pts[0, a]
        for k in range(1, n):
            lo = min(lo, pts[k, a])
            hi = max(hi, pts[k, a])
        s_box[0, a, 0], s_box[0, a, 1] = lo, hi
    root = s_box[0].copy()
    left_of[0], right_of[0] = 0, n
    nodes = 1
    sp = 1
    depth = 1
    while sp > 0:
        depth = max(depth, sp)
        f = sp - 1
        node = s_node[f]
        lft, rgt = left_of[node], right_of[node]
        if s_phase[f] == 0:
            if rgt - lft <= LEAF_SIZE:
                for a in range(3):
                    lo, hi = pts[vind[lft], a], pts[vind[lft], a]
                    for k in range(lft + 1, rgt):
                        lo = min(lo, pts[vind[k], a])
                        hi = max(hi, pts[vind[k], a])
                    box[node, a, 0], box[node, a, 1] = lo, hi
                sp -= 1
                continue
            idx, feat, cut = _middle_split(pts, vind, lft, rgt, s_box[f])
            divfeat[node] = feat
            s_idx[f], s_feat[f], s_cut[f] = idx, feat, cut
            c1 = nodes          # numbered in divideTree's (pre-)order
            nodes += 1
            child1[node] = c1
            left_of[c1], right_of[c1] = lft, lft + idx
            s_phase[f] = 1
            s_node[sp], s_phase[sp] = c1, 0
            s_box[sp] = s_box[f]
            s_box[sp, feat, 1] = np.float32(cut)
            sp += 1
        elif s_phase[f] == 1:
            s_phase[f] = 2
            c2 = nodes
            nodes += 1
            child2[node] = c2
            left_of[c2], right_of[c2] = lft + s_idx[f], rgt
            s_node[sp], s_phase[sp] = c2, 0
            s_box[sp] = s_box[f]
            s_box[sp, s_feat[f], 0] = np.float32(s_cut[f])
            sp += 1
        else:
            c1, c2, feat = child1[node], child2[node], s_feat[f]
            divlow[node] = box[c1, feat, 1]
            divhigh[node] = box[c2, feat, 0]
            for a in range(3):
                box[node, a, 0] = min(box[c1, a, 0], box[c2, a, 0])
                box[node, a, 1] = max(box[c1, a, 1], box[c2, a, 1])
            sp -= 1
    return (vind, child1[:nodes], child2[:nodes], left_of[:nodes], right_of[:nodes],
            divfeat[:nodes], divlow[:nodes], divhigh[:nodes], depth + 1, root)


@njit(cache=True, nogil=True)
def _middle_split(pts, vind, lft, rgt, bbox):
    """middleSplit_ and planeSplit on vind[lft:rgt]: returns (split position, feature, value)."""
    count = rgt - lft
    max_span = bbox[0, 1] - bbox[0, 0]
    for a in range(1, 3):
        span = bbox[a, 1] - bbox[a, 0]
        if span > max_span:
            max_span = span
    max_spread = np.float32(-1.0)
    feat = 0
    for a in range(3):
        span = bbox[a, 1] - bbox[a, 0]
        if np.float64(span) > (1 - _EPS) * np.float64(max_span):
            lo, hi = _min_max(pts, vind, lft, rgt, a)
            spread = hi - lo
            if spread > max_spread:
                feat = a
                max_spread = spread
    split = np.float64((bbox[feat, 0] + bbox[feat, 1]) / np.float32(2.0))
    lo, hi = _min_max(pts, vind, lft, rgt, feat)
    if split < lo:
        cut = np.float64(lo)
    elif split > hi:
        cut = np.float64(hi)
    else:
        cut = split
    # planeSplit: [< cut | == cut | > cut], with nanoflann's swap order (unsigned indices)
    left = 0
    right = count - 1
    while True:
        while left <= right and np.float64(pts[vind[lft + left], feat]) < cut:
            left += 1
        while right != 0 and left <= right and np.float64(pts[vind[lft + right], feat]) >= cut:
            right -= 1
        if left > right or right == 0:
            break
        vind[lft + left], vind[lft + right] = vind[lft + right], vind[lft + left]
        left += 1
        right -= 1
    lim1 = left
    right = count - 1
    while True:
        while left <= right and np.float64(pts[vind[lft + left], feat]) <= cut:
            left += 1
        while right != 0 and left <= right and np.float64(pts[vind[lft + right], feat]) > cut:
            right -= 1
        if left > right or right == 0:
            break
        vind[lft + left], vind[lft + right] = vind[lft + right], vind[lft + left]
        left += 1
        right -= 1
    lim2 = left
    if lim1 > count // 2:
        idx = lim1
    elif lim2 < count // 2:
        idx = lim2
    else:
        idx = count // 2
    return idx, feat, cut


@njit(cache=True, nogil=True)
def _min_max(pts, vind, lft, rgt, a):
    lo, hi = pts[vind[lft], a], pts[vind[lft], a]
    for k in range(lft + 1, rgt):
        v = pts[vind[k], a]
        if v < lo:
            lo = v
        if v > hi:
            hi = v
    return lo, hi


@njit(cache=True, nogil=True)
def pc_error_rows(tree: tuple, pts: np.ndarray, x: np.ndarray, rows: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """pc_error's findMetric query loop for the float32 points x[rows]: 10 neighbours, then 5 more
    while the last is as near as the first, up to 30. Returns per row the number of neighbours
    found and their indices and squared distances in nanoflann's order (−1 / inf pad). Kernel of
    `pc_error_rows_reference`."""
    m = rows.shape[0]
    idx = np.full((m, MAX_ASK), -1, dtype=np.int64)
    dist = np.full((m, MAX_ASK), np.inf)
    found = np.zeros(m, dtype=np.int64)
    depth = tree[8]
    stack = (np.zeros(depth, dtype=np.int64), np.zeros(depth, dtype=np.int64),
             np.zeros(depth), np.zeros(depth))
    for r in range(m):
        k = FIRST_ASK
        while True:
            found[r] = _knn(tree, pts, x[rows[r]], k, idx[r], dist[r], stack)
            if not (dist[r, 0] == dist[r, k - 1] and k + STEP <= MAX_ASK):
                break
            k += STEP
    return found, idx, dist


@njit(cache=True, nogil=True)
def _knn(tree, pts, q, k, out_idx, out_d, stack):
    """nanoflann's findNeighbors with a KNNResultSet of k for the float32 point q: fills
    out_idx/out_d[:count] in nanoflann's order and returns count."""
    vind, child1, child2, left_of, right_of, divfeat, divlow, divhigh, _, root = tree
    s_node, s_phase, s_mind, s_saved = stack
    for t in range(k):
        out_d[t] = np.inf       # the result set's numeric_limits<double>::max()
        out_idx[t] = -1
    count = 0
    dists = np.zeros(3)
    mind = 0.0
    for a in range(3):      # computeInitialDistances, against the root's bbox (float arithmetic)
        if q[a] < root[a, 0]:
            e = q[a] - root[a, 0]
            dists[a] = np.float64(e * e)
            mind += dists[a]
        if q[a] > root[a, 1]:
            e = q[a] - root[a, 1]
            dists[a] = np.float64(e * e)
            mind += dists[a]
    s_node[0], s_phase[0], s_mind[0] = 0, 0, mind
    sp = 1
    while sp > 0:
        f = sp - 1
        node = s_node[f]
        if child1[node] < 0:
            worst = out_d[k - 1]
            for i in range(left_of[node], right_of[node]):
                j = vind[i]
                d = 0.0
                for a in range(3):
                    e = np.float64(q[a] - pts[j, a])
                    d += e * e
                if d < worst:
                    count = _add_point(out_idx, out_d, count, k, d, j)
            sp -= 1
            continue
        feat = divfeat[node]
        val = np.float64(q[feat])
        if (val - divlow[node]) + (val - divhigh[node]) < 0:
            best, other, e = child1[node], child2[node], val - divhigh[node]
        else:
            best, other, e = child2[node], child1[node], val - divlow[node]
        cut = e * e
        if s_phase[f] == 0:
            s_phase[f] = 1
            s_node[sp], s_phase[sp], s_mind[sp] = best, 0, s_mind[f]
            sp += 1
        elif s_phase[f] == 1:
            s_phase[f] = 2
            s_saved[f] = dists[feat]
            m2 = s_mind[f] + cut - dists[feat]
            dists[feat] = cut
            if m2 <= out_d[k - 1]:
                s_node[sp], s_phase[sp], s_mind[sp] = other, 0, m2
                sp += 1
        else:
            dists[feat] = s_saved[f]
            sp -= 1
    return count


@njit(cache=True, nogil=True)
def _add_point(idx, d, count, k, dist, j):
    """KNNResultSet::addPoint (without NANOFLANN_FIRST_MATCH: equal distances keep their
    arrival order)."""
    i = count
    while i > 0:
        if d[i - 1] > dist:
            if i < k:
                d[i] = d[i - 1]
                idx[i] = idx[i - 1]
        else:
            break
        i -= 1
    if i < k:
        d[i] = dist
        idx[i] = j
    return count + 1 if count < k else count


# --- plain-Python transcriptions of nanoflann (recursive, as written there), for the tests ------

def build_tree_reference(pts: np.ndarray) -> tuple:
    """`build_tree` as nanoflann's recursive divideTree / middleSplit_ / planeSplit: returns
    vind, the nodes as [child1, child2, left, right, divfeat, divlow, divhigh] and the root bbox."""
    f32 = np.float32
    n = pts.shape[0]
    p = [[f32(v) for v in row] for row in pts]
    vind = list(range(n))
    nodes: list[list] = []

    def min_max(lft, rgt, a):
        vals = [p[vind[k]][a] for k in range(lft, rgt)]
        return min(vals), max(vals)

    def middle_split(lft, count, bbox):
        max_span = max(f32(bbox[a][1] - bbox[a][0]) for a in range(3))
        max_spread, feat = f32(-1), 0
        for a in range(3):
            if float(f32(bbox[a][1] - bbox[a][0])) > (1 - _EPS) * float(max_span):
                lo, hi = min_max(lft, lft + count, a)
                if f32(hi - lo) > max_spread:
                    feat, max_spread = a, f32(hi - lo)
        split = float(f32(f32(bbox[feat][0] + bbox[feat][1]) / f32(2)))
        lo, hi = min_max(lft, lft + count, feat)
        cut = float(lo) if split < lo else float(hi) if split > hi else split
        lims = []
        left = 0
        for below in (lambda v: v < cut, lambda v: v <= cut):
            right = count - 1
            while True:
                while left <= right and below(p[vind[lft + left]][feat]):
                    left += 1
                while right and left <= right and not below(p[vind[lft + right]][feat]):
                    right -= 1
                if left > right or not right:
                    break
                vind[lft + left], vind[lft + right] = vind[lft + right], vind[lft + left]
                left += 1
                right -= 1
            lims.append(left)
        lim1, lim2 = lims
        idx = lim1 if lim1 > count // 2 else lim2 if lim2 < count // 2 else count // 2
        return idx, feat, cut

    def divide(lft, rgt, bbox):
        me = len(nodes)
        nodes.append([-1, -1, lft, rgt, 0, 0.0, 0.0])
        if rgt - lft <= LEAF_SIZE:
            for a in range(3):
                bbox[a] = list(min_max(lft, rgt, a))
            return me
        idx, feat, cut = middle_split(lft, rgt - lft, bbox)
        nodes[me][4] = feat
        lbox = [list(b) for b in bbox]
        lbox[feat][1] = f32(cut)
        c1 = divide(lft, lft + idx, lbox)
        rbox = [list(b) for b in bbox]
        rbox[feat][0] = f32(cut)
        c2 = divide(lft + idx, rgt, rbox)
        nodes[me][0], nodes[me][1] = c1, c2
        nodes[me][5], nodes[me][6] = float(lbox[feat][1]), float(rbox[feat][0])
        for a in range(3):
            bbox[a] = [min(lbox[a][0], rbox[a][0]), max(lbox[a][1], rbox[a][1])]
        return me

    root = [list(min_max(0, n, a)) for a in range(3)]
    divide(0, n, [list(b) for b in root])
    return vind, nodes, root


def pc_error_rows_reference(pts: np.ndarray, x: np.ndarray, rows: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`pc_error_rows` with the reference tree and nanoflann's recursive searchLevel."""
    f32 = np.float32
    vind, nodes, root = build_tree_reference(pts)
    p = [[f32(v) for v in row] for row in pts]
    m = len(rows)
    idx = np.full((m, MAX_ASK), -1, dtype=np.int64)
    dist = np.full((m, MAX_ASK), np.inf)
    found = np.zeros(m, dtype=np.int64)

    def knn(q, k):
        res_d: list[float] = []       # sorted; equal distances in arrival order
        res_i: list[int] = []

        def worst():
            return res_d[k - 1] if len(res_d) == k else math.inf

        def add(d, j):
            pos = len(res_d)
            while pos > 0 and res_d[pos - 1] > d:
                pos -= 1
            res_d.insert(pos, d)
            res_i.insert(pos, j)
            del res_d[k:], res_i[k:]

        def level(node, mind, dists):
            c1, c2, lft, rgt, feat, low, high = nodes[node]
            if c1 < 0:
                w = worst()
                for t in range(lft, rgt):
                    j = vind[t]
                    d = 0.0
                    for a in range(3):
                        d += float(f32(q[a] - p[j][a])) ** 2
                    if d < w:
                        add(d, j)
                return
            val = float(q[feat])
            if (val - low) + (val - high) < 0:
                best, other, cut = c1, c2, (val - high) * (val - high)
            else:
                best, other, cut = c2, c1, (val - low) * (val - low)
            level(best, mind, dists)
            saved = dists[feat]
            mind = mind + cut - saved
            dists[feat] = cut
            if mind <= worst():
                level(other, mind, dists)
            dists[feat] = saved

        dists = [0.0, 0.0, 0.0]
        mind = 0.0
        for a in range(3):
            for bound in root[a]:
                if (q[a] < bound) if bound is root[a][0] else (q[a] > bound):
                    e = f32(q[a] - bound)
                    dists[a] = float(f32(e * e))
                    mind += dists[a]
        level(0, mind, dists)
        return res_i, res_d

    for r, row in enumerate(rows):
        q = [f32(v) for v in x[row]]
        k = FIRST_ASK
        while True:
            res_i, res_d = knn(q, k)
            if not (len(res_d) == k and res_d[0] == res_d[k - 1] and k + STEP <= MAX_ASK):
                break
            k += STEP
        found[r] = len(res_i)
        idx[r, :len(res_i)] = res_i
        dist[r, :len(res_d)] = res_d
    return found, idx, dist

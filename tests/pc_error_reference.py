"""A slow, literal transcription of pc_error's loops (findMetric, scaleNormals), for the tests.

Brute force instead of a k-d tree: every point's distances to all of the other cloud, sorted by
(distance, index), then pc_error's query sizes (10, +5 up to 30; 5, +5 up to 30 for normals) and
tie rules applied one point at a time. Loading (sorting, --dropdups) is written out here too.
"""
from __future__ import annotations

import math

import numpy as np

F32 = np.float32


def load(pos, col, nrm, dropdups, neighbors_proc):
    """pc_error's PccPointCloud::load: float32, stable lexicographic sort, duplicate runs."""
    pts = [tuple(F32(v) for v in p) for p in pos]
    order = sorted(range(len(pts)), key=lambda i: (pts[i], i))
    out_p, out_c, out_n, out_w = [], [], [], []
    i = 0
    while i < len(order):
        j = i
        while j < len(order) and pts[order[j]] == pts[order[i]]:
            j += 1
        run = order[i:j]
        if dropdups == 0:
            for k in run:
                out_p.append(pts[k])
                out_c.append(None if col is None else tuple(int(v) for v in col[k]))
                out_n.append(None if nrm is None else tuple(F32(v) for v in nrm[k]))
                out_w.append(1)
        else:
            first = run[0]
            if col is None:
                c = None
            elif dropdups == 2:
                c = tuple(sum(int(col[k][ch]) for k in run) // len(run) for ch in range(3))
            else:
                c = tuple(int(v) for v in col[first])
            out_p.append(pts[first])
            out_c.append(c)
            out_n.append(None if nrm is None else tuple(F32(v) for v in nrm[first]))
            out_w.append(len(run) if dropdups == 2 and neighbors_proc == 2 else 1)
        i = j
    return out_p, out_c, out_n, out_w


def sqdist(p, q):
    return sum(float(F32(p[a]) - F32(q[a])) ** 2 for a in range(3))


def knn(p, cloud, k):
    d = sorted((sqdist(p, q), j) for j, q in enumerate(cloud))
    return d[:k]


def ask_with_growth(p, cloud, first, grow):
    """nanoflann queries of `first` results, 5 more while the last equals the first (max 30)."""
    k = first
    res = knn(p, cloud, k)
    while grow and len(res) == k and res[0][0] == res[k - 1][0] and k + 5 <= 30:
        k += 5
        res = knn(p, cloud, k)
    return res


def scale_normals(pa, na, pb):
    """scaleNormals with bAverageNormals: float32 sums."""
    nb = [[F32(0), F32(0), F32(0)] for _ in pb]
    counts = [0] * len(pb)
    for i, p in enumerate(pa):
        res = ask_with_growth(p, pb, 5, True)
        for d, j in res:
            if d == res[0][0]:
                for a in range(3):
                    nb[j][a] = F32(nb[j][a] + na[i][a])
                counts[j] += 1
    for j, p in enumerate(pb):
        if counts[j]:
            nb[j] = [F32(v / F32(counts[j])) for v in nb[j]]
        else:
            res = ask_with_growth(p, pa, 5, True)
            acc, num = [F32(0)] * 3, 0
            for d, i in res:
                if d == res[0][0]:
                    acc = [F32(acc[a] + na[i][a]) for a in range(3)]
                    num += 1
            nb[j] = [F32(v / F32(num)) for v in acc]
    return nb


def yuv(c):
    r, g, b = (float(v) for v in c)
    return (F32((0.2126 * r + 0.7152 * g + 0.0722 * b) / 255.0),
            F32((-0.1146 * r - 0.3854 * g + 0.5000 * b) / 255.0 + 0.5000),
            F32((0.5000 * r - 0.4542 * g - 0.0458 * b) / 255.0 + 0.5000))


def find_metric(px, cx, py, cy, wy, ny):
    """findMetric X→Y: (d1 sum, d1 max, d2 sum, d2 max, colour sums) / counts."""
    d1 = d1max = d2 = d2max = 0.0
    col = [0.0, 0.0, 0.0]
    for i, p in enumerate(px):
        res = ask_with_growth(p, py, 10, True)
        same = [res[0][1]]
        for n in range(1, len(res)):
            if abs(res[n][0] - res[n - 1][0]) < 1e-8:
                same.append(res[n][1])
            else:
                break
        j = res[0][1]
        e = sqdist(p, py[j])
        d1 += e
        d1max = max(d1max, e)
        if ny is not None:
            proj = 0.0
            for k in same:
                dot = F32(F32(F32(F32(p[0]) - F32(py[k][0])) * ny[k][0])
                          + F32(F32(F32(p[1]) - F32(py[k][1])) * ny[k][1]))
                dot = F32(dot + F32(F32(F32(p[2]) - F32(py[k][2])) * ny[k][2]))
                proj += float(F32(dot * dot))
            proj /= len(same)
            d2 += proj
            d2max = max(d2max, proj)
        if cx is not None:
            tot = [sum(wy[k] * cy[k][ch] for k in same) for ch in range(3)]
            w = sum(wy[k] for k in same)
            mean = [math.floor(t / w + 0.5) for t in tot]
            a, b = yuv(cx[i]), yuv(mean)
            for ch in range(3):
                diff = F32(a[ch] - b[ch])
                col[ch] += float(F32(diff * diff))
    n = len(px)
    return dict(d1_mse=d1 / n, d1_max=d1max, d2_mse=d2 / n, d2_max=d2max,
                y_mse=col[0] / n * 255 ** 2, u_mse=col[1] / n * 255 ** 2,
                v_mse=col[2] / n * 255 ** 2)


def pc_error(pos_a, pos_b, col_a, col_b, nrm_a, dropdups=2, neighbors_proc=1):
    """Both directions as pc_error computes them: {"a_to_b": {...}, "b_to_a": {...}}."""
    pa, ca, na, _ = load(pos_a, col_a, nrm_a, dropdups, neighbors_proc)
    pb, cb, _, wb = load(pos_b, col_b, None, dropdups, neighbors_proc)
    wa = load(pos_a, col_a, None, dropdups, neighbors_proc)[3]
    nb = scale_normals(pa, na, pb)
    return {"a_to_b": find_metric(pa, None if col_a is None else ca, pb, cb, wb, nb),
            "b_to_a": find_metric(pb, None if col_b is None else cb, pa, ca, wa, na)}

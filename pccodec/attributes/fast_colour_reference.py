"""Plain-Python reference of the Morton Haar colour (docs/fast-profile.md §3): the transform,
its inverse and the coefficient coding, on lists of [Y, Co, Cg] values already in Morton
order. Tests compare it with the kernels'. Small inputs only."""
from __future__ import annotations

from ..entropy.reference import RefDecoder, RefEncoder, RefModel
from . import fast_colour_common as fc


def _layout(n):
    m = [n]
    while m[-1] > 1:
        m.append((m[-1] + 1) // 2)
    return m                      # m[k-1] = length of level k's sequence, k = 1..K


def forward(values, step_y, step_c, deadzone):
    """(q per level k = 1..K as lists of [q0, q1, q2], dc)."""
    cur = [list(v) for v in values]
    q = []
    for k in range(1, len(_layout(len(values)))):
        nxt, lvl = [], []
        for i in range(len(cur) // 2):
            row = []
            low = []
            for ch in range(3):
                step = step_y[k - 1] if ch == 0 else step_c[k - 1]
                u, h = cur[2 * i][ch], cur[2 * i + 1][ch] - cur[2 * i][ch]
                a = abs(h) if step == 1 else (deadzone * abs(h) + (deadzone - 2) * step // 2) \
                    // (deadzone * step)
                row.append(a if h >= 0 else -a)
                low.append(u + (h >> 1))
            lvl.append(row)
            nxt.append(low)
        if len(cur) % 2:
            nxt.append(cur[-1])
        q.append(lvl)
        cur = nxt
    return q, cur[0]


def inverse(q, dc, step_y, step_c):
    cur = [list(dc)]
    for k in range(len(q), 0, -1):
        nxt = []
        for i, row in enumerate(q[k - 1]):
            u_row, v_row = [], []
            for ch in range(3):
                step = step_y[k - 1] if ch == 0 else step_c[k - 1]
                h = row[ch] * step
                u = cur[i][ch] - (h >> 1)
                u_row.append(u)
                v_row.append(u + h)
            nxt += [u_row, v_row]
        if len(cur) > len(q[k - 1]):
            nxt.append(cur[len(q[k - 1])])
        cur = nxt
    return cur


def _walk(q, step_y, step_c, coder):
    model = RefModel(fc.N_COLOUR_CONTEXTS)
    K = len(q)
    for k in range(K, 0, -1):
        for i in range(len(q[k - 1])):
            for ch in range(3):
                if (step_y if ch == 0 else step_c)[k - 1] == 0:
                    continue
                prev = min(abs(q[k - 1][i - 1][ch]), 2) if i > 0 else 0
                par = min(abs(q[k][i >> 1][ch]), 2) if k < K and (i >> 1) < len(q[k]) else 0
                lc = min(k - 1, fc.LEVEL_CLASSES - 1)
                zc = fc.CTX_ZERO + ((lc * 3 + ch) * 3 + prev) * 3 + par
                mc = fc.CTX_MAG + (lc * 3 + ch) * fc.MAG_PREFIX_CTX
                q[k - 1][i][ch] = coder(model, zc, fc.CTX_SIGN + ch, mc, q[k - 1][i][ch])


def encode_coefficients(q, step_y, step_c) -> bytes:
    enc = RefEncoder()

    def code(model, zc, sc, mc, v):
        enc.bit(model, zc, int(v != 0))
        if v:
            enc.bit(model, sc, int(v < 0))
            enc.uint(model, mc, fc.MAG_PREFIX_CTX, abs(v) - 1)
        return v
    _walk([[list(r) for r in lv] for lv in q], step_y, step_c, code)
    return enc.finish()


def decode_coefficients(data: bytes, n: int, step_y, step_c):
    m = _layout(n)
    q = [[[0, 0, 0] for _ in range(m[k] // 2)] for k in range(len(m) - 1)]
    dec = RefDecoder(data)

    def code(model, zc, sc, mc, _):
        if not dec.bit(model, zc):
            return 0
        neg = dec.bit(model, sc)
        a = dec.uint(model, mc, fc.MAG_PREFIX_CTX, fc.MAG_MAX_BITS) + 1
        return -a if neg else a
    _walk(q, step_y, step_c, code)
    return q

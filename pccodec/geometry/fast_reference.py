"""Plain-Python reference of the level-sliced octree (docs/fast-profile.md §2), written from
the spec's definitions (neighbours found by position, not carried from level to level). Tests
compare its bytes and voxels with the kernels'. Small inputs only."""
from __future__ import annotations

from ..entropy.reference import RefDecoder, RefEncoder, RefModel
from .fast_common import N_GEOM_CONTEXTS, level_class


def _morton(x: int, y: int, z: int, bits: int) -> int:
    c = 0
    for b in range(bits - 1, -1, -1):
        c = (c << 3) | (((x >> b) & 1) << 2) | (((y >> b) & 1) << 1) | ((z >> b) & 1)
    return c


def _levels(voxels, depth):
    """{d: {position: occupancy byte}} for d < depth, and the sorted node lists."""
    occ = [dict() for _ in range(depth)]
    for v in voxels:
        for d in range(depth):
            s = depth - d
            node = (v[0] >> s, v[1] >> s, v[2] >> s)
            c = ((((v[0] >> (s - 1)) & 1) << 2) | (((v[1] >> (s - 1)) & 1) << 1)
                 | ((v[2] >> (s - 1)) & 1))
            occ[d][node] = occ[d].get(node, 0) | (1 << c)
    order = [sorted(o, key=lambda p, d=d: _morton(*p, d)) for d, o in enumerate(occ)]
    return occ, order


def _context(c, o8, node, occ_d, lvc, p):
    lo = hi = f = 0
    for a in range(3):
        ba = 4 >> a
        step = [0, 0, 0]
        if c & ba:
            lo |= ((o8 >> (c - ba)) & 1) << a
            step[a] = 1
            up = (node[0] + step[0], node[1] + step[1], node[2] + step[2])
            if up in occ_d:
                hi |= 1 << a
        else:
            step[a] = -1
            down = (node[0] + step[0], node[1] + step[1], node[2] + step[2])
            if down in occ_d:
                lo |= ((occ_d[down] >> (c + ba)) & 1) << a
                f += sum((occ_d[down] >> k) & 1 for k in range(8) if k & ba)
            hi |= 1 << a
    n = min(bin(o8).count("1"), 3)
    return (((((p * 3 + lvc) * 4 + n) * 8 + hi) * 8 + lo) * 8 + c) * 8 + min(f, 7)


def _bits(depth, occ, order, pocc, coder, model):
    for d in range(depth):
        lvc = level_class(d, depth)
        coder.begin(d)
        for node in order[d]:
            o = occ[d][node] if coder.encoding else 0
            po = pocc[d].get(node) if pocc is not None else None
            o8 = 0
            for c in range(8):
                if c == 7 and o8 == 0:
                    o8 = 128
                    break
                p = 0 if po is None else 1 + ((po >> c) & 1)
                bit = coder.bit(model, _context(c, o8, node, occ[d], lvc, p), (o >> c) & 1)
                o8 |= bit << c
            occ[d][node] = o8
            if not coder.encoding and d + 1 < depth:
                for c in range(8):
                    if (o8 >> c) & 1:
                        child = (2 * node[0] + (c >> 2), 2 * node[1] + ((c >> 1) & 1),
                                 2 * node[2] + (c & 1))
                        order[d + 1].append(child)
                        occ[d + 1][child] = 0
        coder.end(d)


class _Enc:
    encoding = True

    def __init__(self):
        self.parts = []

    def begin(self, d):
        self.e = RefEncoder()

    def bit(self, model, ctx, b):
        self.e.bit(model, ctx, b)
        return b

    def end(self, d):
        self.parts.append(self.e.finish())


def encode_reference(voxels, depth: int, prediction=None) -> bytes:
    """The payload of unique voxels (tuples)."""
    voxels = [tuple(int(c) for c in v) for v in voxels]
    if not voxels or depth == 0:
        return b""
    occ, order = _levels(voxels, depth)
    pocc = _levels([tuple(int(c) for c in v) for v in prediction], depth)[0] \
        if prediction is not None and len(prediction) else None
    enc = _Enc()
    _bits(depth, occ, order, pocc, enc, RefModel(N_GEOM_CONTEXTS))
    return b"".join(len(p).to_bytes(4, "little") for p in enc.parts) + b"".join(enc.parts)


class _Dec:
    encoding = False

    def __init__(self, payload, depth):
        self.payload = payload
        sizes = [int.from_bytes(payload[4 * d:4 * d + 4], "little") for d in range(depth)]
        self.starts = [4 * depth + sum(sizes[:d]) for d in range(depth)]
        self.sizes = sizes

    def begin(self, d):
        self.dec = RefDecoder(self.payload[self.starts[d]:self.starts[d] + self.sizes[d]])

    def bit(self, model, ctx, b):
        return self.dec.bit(model, ctx)

    def end(self, d):
        pass


def decode_reference(payload: bytes, depth: int, prediction=None) -> list[tuple[int, int, int]]:
    """Voxels in Morton order (no error checks: for valid payloads)."""
    if depth == 0 or not payload:
        return [(0, 0, 0)] if depth == 0 else []
    occ = [dict() for _ in range(depth)]
    order = [[] for _ in range(depth)]
    occ[0][(0, 0, 0)] = 0
    order[0].append((0, 0, 0))
    pocc = _levels([tuple(int(c) for c in v) for v in prediction], depth)[0] \
        if prediction is not None and len(prediction) else None
    _bits(depth, occ, order, pocc, _Dec(payload, depth), RefModel(N_GEOM_CONTEXTS))
    out = []
    for node in order[depth - 1]:
        o = occ[depth - 1][node]
        for c in range(8):
            if (o >> c) & 1:
                out.append((2 * node[0] + (c >> 2), 2 * node[1] + ((c >> 1) & 1),
                            2 * node[2] + (c & 1)))
    return out

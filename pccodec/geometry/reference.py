"""Plain-Python reference of the octree geometry coder (docs/geometry-coding.md).

Slow and set/dict based on purpose: it follows the normative description cell by cell (no
window masks, no neighbour lists, no hashing tables of nodes) so that tests can check the numba
kernels of octree_encoder / octree_decoder against it byte for byte on small inputs.
"""
from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..entropy.model_common import PROB_HALF, PROB_MAX, PROB_MIN
from ..entropy.reference import RefApm, RefDecoder, RefEncoder, RefMixer, RefModel
from .octree_common import (BASE_C, FLAG_FRESH, FLAG_PREDICTED, N_APM, N_BANDS, N_MIX_INPUTS,
                            N_MIX_SETS, N_SEL_BASE, contexts, pred_state)

Cell = tuple[int, int, int]
CUBE = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
FACES = [o for o in CUBE if abs(o[0]) + abs(o[1]) + abs(o[2]) == 1]
EDGES = [o for o in CUBE if abs(o[0]) + abs(o[1]) + abs(o[2]) == 2]


def morton_key(cell: Cell, bits: int) -> int:
    x, y, z = cell
    key = 0
    for b in reversed(range(bits)):
        key = (key << 3) | (((x >> b) & 1) << 2) | (((y >> b) & 1) << 1) | ((z >> b) & 1)
    return key


def _sparse_model() -> RefModel:
    m = RefModel(0)
    m.ctx = defaultdict(lambda: [PROB_HALF, PROB_HALF, 0])
    return m


def _child(node: Cell, i: int) -> Cell:
    return (2 * node[0] + (i >> 2), 2 * node[1] + ((i >> 1) & 1), 2 * node[2] + (i & 1))


def _child_index(cell: Cell) -> int:
    return ((cell[0] & 1) << 2) | ((cell[1] & 1) << 1) | (cell[2] & 1)


def _pred_sets(prediction, depth: int) -> list[set[Cell]] | None:
    """Predicted occupied cells at every level 0..depth; out-of-grid voxels are dropped."""
    if prediction is None:
        return None
    pts = [tuple(int(c) for c in p) for p in np.asarray(prediction).reshape(-1, 3)]
    pts = [p for p in pts if all(0 <= c < (1 << depth) for c in p)]
    return [{(x >> (depth - lv), y >> (depth - lv), z >> (depth - lv)) for x, y, z in pts}
            for lv in range(depth + 1)]


def _contexts(node: Cell, j: int, i: int, nodes_index: dict[Cell, int], occupied: set[Cell],
              band: int, pred: set[Cell] | None) -> tuple[list[int], int]:
    """Model contexts and mixer set of child i of node j (j = its Morton rank at its level)."""
    child = _child(node, i)
    k27 = u27 = 0
    for bit, (a, b, c) in enumerate(CUBE):
        cell = (child[0] + a, child[1] + b, child[2] + c)
        parent = (cell[0] >> 1, cell[1] >> 1, cell[2] >> 1)
        if parent not in nodes_index:
            continue                                    # known empty
        if parent == node:
            known = _child_index(cell) < i              # siblings coded before child i
        else:
            known = nodes_index[parent] < j             # neighbour nodes coded before j
        if known:
            if cell in occupied:
                k27 |= 1 << bit
        else:
            u27 |= 1 << bit
    n27 = sum(1 << bit for bit, (a, b, c) in enumerate(CUBE)
              if (node[0] + a, node[1] + b, node[2] + c) in nodes_index)
    sib = sum(1 << q for q in range(i) if _child(node, q) in occupied)
    pstate = None
    if pred is not None:
        nf = sum((child[0] + a, child[1] + b, child[2] + c) in pred for a, b, c in FACES)
        ne = sum((child[0] + a, child[1] + b, child[2] + c) in pred for a, b, c in EDGES)
        pstate = pred_state(child in pred, nf, ne)
    return contexts(k27, u27, n27, sib, i, band, pstate)


class RefGeometryState:
    """The context models, the mixer and the APM, driven bit by bit (docs: "Probability"):
    the plain-Python GeometryState, carried from payload to payload the same way."""

    def __init__(self) -> None:
        self.model = _sparse_model()
        self.mixer = RefMixer(N_MIX_SETS, N_MIX_INPUTS)
        self.apm = RefApm(N_APM)

    def p16(self, ctx: list[int], sel: int) -> int:
        s = []
        for c in ctx:
            fast, slow, _ = self.model.ctx[c]
            s += [RefMixer.stretch(fast), RefMixer.stretch(slow)]
        s.append(256)                                   # bias input
        uses = self.model.ctx[ctx[0]][2]
        sel += N_SEL_BASE * min(uses.bit_length(), 7)       # confidence of model A
        self.s, self.sel, self.actx = s, sel, (ctx[2] - BASE_C) // N_BANDS
        self.p12 = self.mixer.mix(sel, s)
        pa, self.knot = self.apm.refine(self.actx, self.p12)
        return min(max((self.p12 * 16 + 3 * pa) >> 2, PROB_MIN), PROB_MAX)

    def learn(self, ctx: list[int], bit: int) -> None:
        self.apm.update(self.actx, self.knot, bit)
        for c in ctx:
            self.model.update(c, bit)
        self.mixer.update(self.sel, self.s, self.p12, bit)


def ref_encode(voxels, depth: int, prediction=None,
               state: RefGeometryState | None = None, fresh: bool = False) -> bytes:
    """Reference encoding; `state` (fresh when None) is where coding starts, left as it ends;
    `fresh` resets it first and sets FLAG_FRESH."""
    pts = {tuple(int(c) for c in p) for p in np.asarray(voxels).reshape(-1, 3)}
    header = bytes([(FLAG_PREDICTED if prediction is not None else 0)
                    | (FLAG_FRESH if fresh else 0)])
    if fresh and state is not None:
        state.__init__()
    if not pts or depth == 0:
        return header
    pred = _pred_sets(prediction, depth)
    enc, pr = RefEncoder(), (RefGeometryState() if state is None else state)
    for level in range(depth):
        sh = depth - level
        nodes = sorted({(x >> sh, y >> sh, z >> sh) for x, y, z in pts},
                       key=lambda c: morton_key(c, level))
        index = {c: j for j, c in enumerate(nodes)}
        children = {(x >> (sh - 1), y >> (sh - 1), z >> (sh - 1)) for x, y, z in pts}
        band = min(depth - 1 - level, 2)
        for j, node in enumerate(nodes):
            any_child = False
            for i in range(8):
                bit = int(_child(node, i) in children)
                if i == 7 and not any_child:
                    continue                            # inferred occupied
                ctx, sel = _contexts(node, j, i, index, children, band,
                                     pred[level + 1] if pred else None)
                enc.bit_p(pr.p16(ctx, sel), bit)
                pr.learn(ctx, bit)
                any_child |= bool(bit)
    return header + enc.finish()


def ref_decode(payload: bytes, depth: int, num_points: int, max_depth: int | None = None,
               prediction=None, state: RefGeometryState | None = None) -> list[Cell]:
    """Reference decoding of a well-formed payload: the voxels (level max_depth) in Morton order.
    No hostile-input checks: this is the model of the process, not a product decoder."""
    stop = depth if max_depth is None else max_depth
    if payload[0] & FLAG_FRESH and state is not None:
        state.__init__()
    if num_points == 0:
        return []
    pred = _pred_sets(prediction, depth)
    dec, pr = RefDecoder(payload[1:]), (RefGeometryState() if state is None else state)
    nodes = [(0, 0, 0)]
    for level in range(stop):
        index = {c: j for j, c in enumerate(nodes)}
        decoded: set[Cell] = set()
        out: list[Cell] = []
        band = min(depth - 1 - level, 2)
        for j, node in enumerate(nodes):
            any_child = False
            for i in range(8):
                if i == 7 and not any_child:
                    bit = 1
                else:
                    ctx, sel = _contexts(node, j, i, index, decoded, band,
                                         pred[level + 1] if pred else None)
                    bit = dec.bit_p(pr.p16(ctx, sel))
                    pr.learn(ctx, bit)
                if bit:
                    decoded.add(_child(node, i))
                    out.append(_child(node, i))
                    any_child = True
        nodes = out
    return nodes

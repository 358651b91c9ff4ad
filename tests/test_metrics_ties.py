"""pc_error's tie rule: equidistant nearest neighbours are averaged, not picked by a k-d tree.

Expected values are worked out by hand below (small clouds whose distances are exact), then a
literal brute-force transcription of pc_error's loops (pc_error_reference.py) is compared with
pccodec.metrics on random grid clouds full of ties, and the numba kernel with its reference.
"""
import math

import numpy as np
import pytest

from pccodec.metrics import compute_metrics
from pccodec.metrics.nanoflann_order import (build_tree, build_tree_reference, pc_error_rows,
                                             pc_error_rows_reference)
from pccodec.metrics.neighbours import (FIRST_ASK, MAX_NEIGHBOURS, _grid_shape, grid_cells,
                                        neighbour_rows, neighbour_rows_reference)

from pc_error_reference import pc_error as reference_pc_error

CORNERS = np.array([[x, y, z] for x in (0, 2) for y in (0, 2) for z in (0, 2)], float)
# corner k has colour (10k + 1, 5k, 3k): sums 288, 140, 84 over the 8 corners
CORNER_COLOURS = np.array([[10 * k + 1, 5 * k, 3 * k] for k in range(8)], np.uint8)
CENTRE = np.array([[1.0, 1.0, 1.0]])
CENTRE_COLOUR = np.array([[100, 150, 200]], np.uint8)


def y_of(rgb):
    """pc_error's Y in 0..1 as float32, on the 0..255 scale we report."""
    r, g, b = (float(v) for v in rgb)
    return float(np.float32((0.2126 * r + 0.7152 * g + 0.0722 * b) / 255.0)) * 255.0


def test_centre_of_a_cube_averages_all_eight_corners():
    n = np.array([[0.6, 0.8, 0.0]])
    m = compute_metrics(CENTRE, CORNERS, colours_a=CENTRE_COLOUR, colours_b=CORNER_COLOURS,
                        normals_a=n)
    # D1: every corner is √3 from the centre, both ways.
    assert m.a_to_b.d1_mse == 3.0 and m.b_to_a.d1_mse == 3.0
    assert m.hausdorff == 3.0 and m.hausdorff_distance == pytest.approx(math.sqrt(3))
    # Colour A→B: the mean of the 8 corners, rounded half up per channel:
    # 288/8 = 36, 140/8 = 17.5 → 18, 84/8 = 10.5 → 11 (a k-d tree's single answer would be one
    # corner; rounding half to even would give 18 and 10).
    expect = (y_of((100, 150, 200)) - y_of((36, 18, 11))) ** 2
    assert m.a_to_b.y_mse == pytest.approx(expect, rel=1e-6)
    # B→A: each corner against the centre, averaged over the 8 corners.
    expect_ba = np.mean([(y_of(c) - y_of((100, 150, 200))) ** 2 for c in CORNER_COLOURS])
    assert m.b_to_a.y_mse == pytest.approx(expect_ba, rel=1e-6)
    # D2: each corner receives the centre's normal (it is one of the centre's equidistant
    # neighbours). The errors (±1, ±1, ±1) project to ±0.6 ± 0.8: 1.4² for four corners, 0.2² for
    # the other four; pc_error averages them: (4·1.96 + 4·0.04) / 8 = 1.
    assert m.a_to_b.d2_mse == pytest.approx(1.0, rel=1e-6)
    assert m.b_to_a.d2_mse == pytest.approx(1.0, rel=1e-6)
    assert m.a_to_b.d2_max == pytest.approx(1.0, rel=1e-6)      # per point: the mean, 1
    assert m.b_to_a.d2_max == pytest.approx(1.96, rel=1e-6)


# Corner 0 given three times, with colours (1,0,0), (2,0,0), (4,0,0).
DUP_COLOURS = np.concatenate([[[1, 0, 0], [2, 0, 0], [4, 0, 0]], CORNER_COLOURS[1:]]).astype(
    np.uint8)
DUP_CORNERS = np.concatenate([CORNERS[:1], CORNERS[:1], CORNERS[:1], CORNERS[1:]])


@pytest.mark.parametrize("dropdups, neighbors_proc, mean", [
    # merged corner 0: floor(7/3) = 2; others sum to 287, 140, 84 over 7 corners
    (2, 1, (36, 18, 11)),      # (2 + 287)/8 = 36.1, 140/8 = 17.5 → 18, 84/8 = 10.5 → 11
    (2, 2, (29, 14, 8)),       # weighted 3:1: (6 + 287)/10 = 29.3, 140/10, 84/10 = 8.4
    (1, 1, (36, 18, 11)),      # the first copy (1,0,0): (1 + 287)/8 = 36
    (0, 1, (29, 14, 8)),       # all 10 points tie (more than the 10 pc_error asks for first):
                               # (1 + 2 + 4 + 287)/10 = 29.4, 14, 8.4
])
def test_duplicates_and_weights_in_the_tie_average(dropdups, neighbors_proc, mean):
    m = compute_metrics(CENTRE, DUP_CORNERS, colours_a=CENTRE_COLOUR, colours_b=DUP_COLOURS,
                        point_to_plane=False, dropdups=dropdups, neighbors_proc=neighbors_proc)
    expect = (y_of((100, 150, 200)) - y_of(mean)) ** 2
    assert m.a_to_b.y_mse == pytest.approx(expect, rel=1e-6)
    assert m.points_b == (10 if dropdups == 0 else 8)


def test_more_than_30_duplicates_keep_nanoflanns_30():
    # 40 copies of the origin (dropdups 0 keeps them all, in file order), red 0..39. pc_error
    # averages 30 of them, the ones nanoflann's tree meets first. Its build splits 40 equal
    # points in the middle without swapping (20 + 20, then leaves of 10: 0-9, 10-19, 20-29,
    # 30-39); a query at the split value goes to the second child first, so it meets 30-39,
    # 20-29, 10-19, and at the 0-9 leaf the set is full at distance 0 and takes none.
    # Mean red (10 + … + 39)/30 = 24.5 → 25 (the lowest 30 indices would give 14.5 → 15).
    b = np.zeros((40, 3))
    col = np.array([[k, 0, 0] for k in range(40)], np.uint8)
    m = compute_metrics(np.zeros((1, 3)), b, colours_a=np.zeros((1, 3), np.uint8),
                        colours_b=col, point_to_plane=False, dropdups=0)
    assert m.a_to_b.y_mse == pytest.approx(y_of((25, 0, 0)) ** 2, rel=1e-6)


def test_twelve_equidistant_points_are_all_averaged():
    # The 12 vertices of a cuboctahedron, all √2 from the origin: more than pc_error's first
    # query of 10, so it asks for 15 and averages all 12.
    signs = [(s, t) for s in (1, -1) for t in (1, -1)]
    b = np.array([(s, t, 0) for s, t in signs] + [(s, 0, t) for s, t in signs]
                 + [(0, s, t) for s, t in signs], float)
    assert len(b) == 12 and np.all((b ** 2).sum(1) == 2)
    col = np.array([[10 * k + 5, k, 0] for k in range(12)], np.uint8)
    # R: (10·66 + 60)/12 = 60; G: 66/12 = 5.5 → 6; B: 0
    m = compute_metrics(np.zeros((1, 3)), b, colours_a=np.zeros((1, 3), np.uint8),
                        colours_b=col, point_to_plane=False)
    assert m.a_to_b.y_mse == pytest.approx(y_of((60, 6, 0)) ** 2, rel=1e-6)


def test_near_equal_distances_chain_within_1e8():
    # Squared distances 1e-8 and 1.21e-8 differ by less than pc_error's 1e-8 threshold: a tie;
    # 4e-8 is 2.8e-8 past the second: not one.
    b = np.array([[1e-4, 0, 0], [0, 1.1e-4, 0], [0, 0, 2e-4]])
    col = np.array([[10, 0, 0], [21, 0, 0], [255, 255, 255]], np.uint8)
    m = compute_metrics(np.zeros((1, 3)), b, colours_a=np.zeros((1, 3), np.uint8),
                        colours_b=col, point_to_plane=False, peak=1.0)
    assert m.a_to_b.y_mse == pytest.approx(y_of((16, 0, 0)) ** 2, rel=1e-6)   # 15.5 → 16


# --- against the brute-force transcription ----------------------------------------------------

def _random_pair(seed):
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 6, size=(70, 3)).astype(float)
    # B: a coarser grid of A plus a few stray points: ties everywhere, duplicates in both.
    b = np.concatenate([np.floor(a[::2] / 2 + 0.5) * 2, rng.integers(0, 6, size=(8, 3))])
    ca = rng.integers(0, 256, size=(len(a), 3), dtype=np.uint8)
    cb = rng.integers(0, 256, size=(len(b), 3), dtype=np.uint8)
    na = rng.normal(size=a.shape)
    na /= np.linalg.norm(na, axis=1, keepdims=True)
    return a, b, ca, cb, na


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("dropdups, neighbors_proc", [(2, 1), (2, 2), (1, 1), (0, 1)])
def test_matches_brute_force_pc_error(seed, dropdups, neighbors_proc):
    a, b, ca, cb, na = _random_pair(seed)
    ref = reference_pc_error(a, b, ca, cb, na, dropdups, neighbors_proc)
    m = compute_metrics(a, b, colours_a=ca, colours_b=cb, normals_a=na, dropdups=dropdups,
                        neighbors_proc=neighbors_proc)
    for name, ours in (("a_to_b", m.a_to_b), ("b_to_a", m.b_to_a)):
        for key, want in ref[name].items():
            assert getattr(ours, key) == pytest.approx(want, rel=1e-9, abs=1e-12), (name, key)


@pytest.mark.parametrize("cell", [None, 0.3, 1.7, 50.0])
def test_neighbour_kernel_matches_brute_force(cell):
    # Grid points with duplicates, the same jittered (near-ties that chain within 1e-8 or
    # not), and queries inside and outside Y's box; the grid's cell size must not matter.
    rng = np.random.default_rng(11)
    y = rng.integers(0, 6, size=(150, 3)).astype(float)
    near_origin = [[1e-4, 0, 0], [0, 1.1e-4, 0], [0, 0, 1.2e-4], [1.3e-4, 0, 0]]  # a 1e-8 chain
    y = np.concatenate([y, y[:40], y[:4], y[:4], np.repeat([[3.0, 3, 3]], 70, axis=0),
                        y[:20] + rng.normal(scale=1e-5, size=(20, 3)), near_origin])
    x = np.concatenate([rng.integers(-6, 14, size=(300, 3)) * 0.5, [[0, 0, 0], [3, 3, 3]],
                        [[1e6, 2, 2], [-1e6, -1e6, 3], [2.5, 1e5, -7]]])      # far outside
    lo, h, dims = _grid_shape(y)
    if cell is not None:
        h = cell
        dims = ((y.max(axis=0) - lo) // h).astype(np.int64) + 1
    start, order, ys = grid_cells(y, lo, h, dims)
    for keep in (FIRST_ASK, MAX_NEIGHBOURS):
        got = neighbour_rows(x, ys, lo, h, dims, start, order, np.arange(len(x)), keep)
        want = neighbour_rows_reference(x, y, keep)
        for g, w in zip(got, want):
            assert np.array_equal(g, w)
    counts, exact, _, tied, _ = want
    assert (counts > FIRST_ASK).any() and (counts > exact).any() and tied.any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nanoflann_kernels_match_their_transcription(seed):
    # Grid points with runs of duplicates (and, for seed 2, all equal): the tree (permutation and
    # nodes) and pc_error's query loop must agree with the recursive transcription.
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 5, size=(300, 3)).astype(np.float32)
    y = np.zeros((64, 3), np.float32) if seed == 2 else np.repeat(y[:60], 5, axis=0)
    if seed == 1:
        y = (y + rng.normal(scale=0.3, size=y.shape)).astype(np.float32)
    x = (rng.integers(-2, 7, size=(40, 3)) * 0.5).astype(np.float32)
    tree = build_tree(y)
    vind, nodes, _ = build_tree_reference(y)
    assert np.array_equal(tree[0], vind) and len(tree[1]) == len(nodes)
    for c in range(1, 8):
        assert np.array_equal(tree[c], [node[c - 1] for node in nodes])
    for g, w in zip(pc_error_rows(tree, y, x, np.arange(len(x))),
                    pc_error_rows_reference(y, x, np.arange(len(x)))):
        assert np.array_equal(g, w)


def test_ties_nanoflann_cannot_settle_are_reported():
    # A point 1e30 away from a row of 1000: in float32 every distance is the same, so all 1000
    # tie; nanoflann's float bound overflows and its search finds only the first leaf (pc_error
    # warns that neighbours could not be found). We keep 30 and say so.
    y = np.stack([np.arange(1000.0), np.zeros(1000), np.zeros(1000)], axis=1)
    m = compute_metrics(np.array([[-1e30, 0.0, 0.0]]), y, point_to_plane=False)
    assert len(m.warnings) == 1 and m.warnings[0].startswith("1 points have more tied")

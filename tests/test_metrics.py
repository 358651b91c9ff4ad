"""pccodec.metrics and spc-metrics against values derived independently of the implementation."""
import csv
import json
import math

import numpy as np
import pytest

from pccodec.cli.spc_metrics import main as spc_metrics
from pccodec.datasets import loot_frame, shared_dir
from pccodec.errors import InputError
from pccodec.metrics import (compute_metrics, estimate_normals, geometry_psnr, prepare_cloud,
                             rgb_to_ycbcr_bt709, transfer_normals)
from pccodec.metrics.neighbours import Neighbours
from pccodec.ply import read_ply, write_ply

PEAK = 1023.0


def _grid(nx, ny, nz, spacing=1.0):
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    return g.reshape(-1, 3).astype(np.float64) * spacing


# --- geometry ----------------------------------------------------------------------------------

@pytest.mark.parametrize("d", [0.25, 0.3, 0.49])
def test_known_shift_gives_d_squared(d):
    a = _grid(8, 8, 8) + 100.0
    b = a + [d, 0.0, 0.0]
    m = compute_metrics(a, b, point_to_plane=False)
    # Half a spacing or less: every point's nearest neighbour is its own shifted copy. pc_error
    # reads coordinates as float32, so the shift is d as float32 makes it at 100..107.
    shift = (b.astype(np.float32) - a.astype(np.float32)).astype(np.float64)[:, 0]
    assert m.a_to_b.d1_mse == pytest.approx(float(np.mean(shift ** 2)), rel=1e-12)
    assert m.b_to_a.d1_mse == pytest.approx(float(np.mean(shift ** 2)), rel=1e-12)
    assert m.d1_mse == pytest.approx(d * d, rel=1e-4)
    assert m.d1_psnr == pytest.approx(10 * math.log10(3 * PEAK ** 2 / d ** 2), abs=1e-4)
    # pc_error's Hausdorff is the largest squared distance; ours in input units beside it.
    assert m.hausdorff == float(np.max(shift ** 2))
    assert m.hausdorff_distance == pytest.approx(d, rel=1e-4)


def test_dyadic_shift_is_exact():
    a = _grid(6, 6, 6)
    m = compute_metrics(a, a + [0.25, 0, 0], point_to_plane=False)
    assert m.d1_mse == 0.0625


def test_plane_shift_along_normal_and_in_plane():
    # A plane z = 0; B is the plane moved by h along its normal and s within it.
    a = _grid(20, 20, 1)
    h, s = 0.4, 0.3
    b = a + [s, 0.0, h]
    m = compute_metrics(a, b)
    # (tolerances: pc_error's float32 coordinates hold 0.3 and 0.4 to about 1e-8)
    assert m.d1_mse == pytest.approx(s * s + h * h, rel=1e-6)
    # Point-to-plane ignores the in-plane part: h² in both directions.
    assert m.a_to_b.d2_mse == pytest.approx(h * h, rel=1e-6)
    assert m.b_to_a.d2_mse == pytest.approx(h * h, rel=1e-6)
    assert m.d2_psnr == pytest.approx(10 * math.log10(3 * PEAK ** 2 / h ** 2), abs=1e-6)
    assert m.normals.startswith("estimated")


def test_given_normals_are_used():
    a = _grid(10, 10, 1)
    b = a + [0.0, 0.0, 0.3]
    tilted = np.tile([0.0, 0.6, 0.8], (len(a), 1))      # deliberately not the true normal
    m = compute_metrics(a, b, normals_a=tilted)
    assert m.normals == "given" and m.warnings == []
    assert m.b_to_a.d2_mse == pytest.approx((0.3 * 0.8) ** 2, rel=1e-6)
    # pc_error uses normals as they are: five times as long, 25 times the error, and a warning.
    m5 = compute_metrics(a, b, normals_a=tilted * 5.0)
    assert m5.b_to_a.d2_mse == pytest.approx((0.3 * 0.8 * 5) ** 2, rel=1e-6)
    assert len(m5.warnings) == 1 and "not unit length" in m5.warnings[0]


def test_identical_clouds_are_infinite_psnr():
    rng = np.random.default_rng(1)
    a = rng.integers(0, 1024, size=(2000, 3)).astype(np.float64)
    col = rng.integers(0, 256, size=(2000, 3), dtype=np.uint8)
    m = compute_metrics(a, a.copy(), colours_a=col, colours_b=col.copy())
    d = m.as_dict()
    assert d["d1_mse"] == 0 and d["d2_mse"] == 0 and d["hausdorff"] == 0
    for key in ("d1_psnr", "d2_psnr", "y_psnr", "u_psnr", "v_psnr"):
        assert d[key] == math.inf


def test_symmetric_value_is_the_worse_direction():
    # A line of 10 points, B keeps the even ones: half of A is 1 away from B, all of B is on A.
    a = np.zeros((10, 3))
    a[:, 0] = np.arange(10)
    b = a[::2]
    m = compute_metrics(a, b, point_to_plane=False)
    assert m.a_to_b.d1_mse == 0.5 and m.b_to_a.d1_mse == 0.0
    assert m.d1_mse == 0.5 and m.d1_psnr == geometry_psnr(0.5, PEAK)
    # Swapping the clouds swaps the directions but not the final value.
    m2 = compute_metrics(b, a, point_to_plane=False)
    assert (m2.a_to_b.d1_mse, m2.b_to_a.d1_mse, m2.d1_mse) == (0.0, 0.5, 0.5)


def test_peak_changes_psnr_as_defined():
    a = _grid(5, 5, 5)
    m = compute_metrics(a, a + [0.5, 0, 0], point_to_plane=False, peak=511)
    assert m.d1_psnr == pytest.approx(10 * math.log10(3 * 511 ** 2 / 0.25), abs=1e-9)


# --- colour ------------------------------------------------------------------------------------

def test_bt709_matrix_rows():
    # White and black are grey (chroma 128), and Y of pure colours is the BT.709 weights·255.
    ycc = rgb_to_ycbcr_bt709(np.array([[255, 255, 255], [0, 0, 0], [255, 0, 0], [0, 255, 0]]))
    assert ycc[0].tolist() == [255, 128, 128] and ycc[1].tolist() == [0, 128, 128]
    assert ycc[2, 0] == round(0.2126 * 255) and ycc[3, 0] == round(0.7152 * 255)


@pytest.mark.parametrize("delta", [1, 3, 10])
def test_uniform_colour_offset(delta):
    rng = np.random.default_rng(2)
    a = _grid(10, 10, 10)
    ca = rng.integers(20, 200, size=(len(a), 3), dtype=np.uint8)
    cb = ca + np.uint8(delta)
    m = compute_metrics(a, a.copy(), colours_a=ca, colours_b=cb, point_to_plane=False)
    # A grey offset moves Y by delta (the weights sum to 1) and chroma not at all; pc_error's
    # float32 Y in 0..1 leaves rounding of a few 1e-7 relative.
    assert m.colour_mse("y") == pytest.approx(delta ** 2, rel=1e-5)
    assert m.colour_psnr("y") == pytest.approx(10 * math.log10(255 ** 2 / delta ** 2), abs=1e-4)
    assert m.colour_psnr("u") > 100 and m.colour_psnr("v") > 100


def test_colour_needs_colours_on_both():
    a = _grid(3, 3, 3)
    with pytest.raises(InputError, match="colours on both"):
        compute_metrics(a, a, colours_a=np.zeros((27, 3), np.uint8), colour=True)
    with pytest.raises(InputError, match="0..255"):
        compute_metrics(a, a, colours_a=np.full((27, 3), 300), colours_b=np.zeros((27, 3)))


# --- duplicates (pc_error's --dropdups) --------------------------------------------------------

_DUP_POS = np.array([[1, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0]], float)
_DUP_COL = np.array([[0, 0, 1], [10, 20, 30], [100, 100, 100], [20, 40, 60], [30, 0, 1]])


def test_dropdups_2_averages_colours_truncated():
    m = prepare_cloud(_DUP_POS, _DUP_COL, dropdups=2)
    assert m.duplicates == 3 and m.positions.tolist() == [[0, 0, 0], [1, 0, 0]]
    # (10+20+30)/3, (20+40+0)/3, (30+60+1)/3 = 30.33 -> 30; (0+100)/2, (1+100)/2 = 50.5 -> 50
    assert m.colours.tolist() == [[20, 20, 30], [50, 50, 50]]
    assert m.weights.tolist() == [1, 1]
    assert prepare_cloud(_DUP_POS, _DUP_COL, dropdups=2, neighbors_proc=2).weights.tolist() \
        == [3, 2]


def test_dropdups_1_keeps_the_first_and_0_keeps_all():
    one = prepare_cloud(_DUP_POS, _DUP_COL, dropdups=1)
    assert one.colours.tolist() == [[10, 20, 30], [0, 0, 1]]       # first in file order
    zero = prepare_cloud(_DUP_POS, _DUP_COL, dropdups=0)
    assert zero.duplicates == 3 and len(zero.positions) == 5
    assert zero.colours.tolist() == [[10, 20, 30], [20, 40, 60], [30, 0, 1], [0, 0, 1],
                                     [100, 100, 100]]            # sorted, stable


def test_prepare_float_positions_and_none():
    pos = np.array([[0.5, 0.25, 0.0], [0.5, 0.25, 0.0], [0.5, 0.25, 1e-9]])
    m = prepare_cloud(pos)
    assert m.duplicates == 1 and m.colours is None and len(m.positions) == 2
    # pc_error reads positions as float32: values closer than that merge too
    assert prepare_cloud(np.array([[1.0, 0, 0], [1.0 + 1e-9, 0, 0]])).duplicates == 1


def test_duplicates_in_decoded_cloud_are_averaged_before_comparing():
    rng = np.random.default_rng(3)
    a = _grid(6, 6, 6)
    ca = rng.integers(10, 240, size=(len(a), 3), dtype=np.uint8)
    # Every point of A comes back twice, once darker and once brighter by the same amount.
    b = np.concatenate([a, a])
    cb = np.concatenate([ca - np.uint8(7), ca + np.uint8(7)])
    m = compute_metrics(a, b, colours_a=ca, colours_b=cb)
    assert m.duplicates_b == len(a) and m.points_b == len(a)
    assert m.d1_mse == 0 and m.colour_psnr("y") == math.inf
    # Without merging, the nearest of the two copies would be off by 7.
    assert m.colour_psnr("u") == math.inf


# --- normals -----------------------------------------------------------------------------------

def test_estimated_normals_of_plane_and_sphere():
    plane = _grid(12, 12, 1) @ np.linalg.qr(np.random.default_rng(4).normal(size=(3, 3)))[0]
    n = estimate_normals(plane)
    true = np.cross(plane[1] - plane[0], plane[12] - plane[0])
    true /= np.linalg.norm(true)
    assert np.allclose(np.abs(n @ true), 1.0, atol=1e-9)
    # Canonical sign: the largest component of each normal is positive.
    assert np.all(n[np.arange(len(n)), np.argmax(np.abs(n), 1)] > 0)
    rng = np.random.default_rng(5)
    u = rng.normal(size=(20000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    ns = estimate_normals(u * 100.0)
    assert np.median(np.abs(np.einsum("ij,ij->i", ns, u))) > 0.999


def _nbrs(rows, exact):
    ptr = np.cumsum([0] + [len(r) for r in rows])
    return Neighbours(ptr, np.array([j for r in rows for j in r]), np.array(exact),
                      np.zeros(len(rows)))


def test_transfer_normals_averages_contributions():
    na = np.array([[0, 0, 1.0], [0, 1.0, 0], [1.0, 0, 0]])
    # A0, A1 -> B0; A2 at exactly the same distance from B1 and B2 (a tie: both get its normal),
    # and also near B3 by a hair more (a chain tie, not exact: B3 gets nothing from A2).
    a_to_b = _nbrs([[0], [0], [1, 2, 3]], [1, 1, 2])
    # Nobody chose B3: it takes the mean of the normals of A at exactly its nearest distance.
    b_to_a = _nbrs([[0], [2], [2], [0, 1, 2]], [1, 1, 1, 2])
    nb = transfer_normals(na, a_to_b, b_to_a)
    assert nb.tolist() == [[0, 0.5, 0.5], [1, 0, 0], [1, 0, 0], [0, 0.5, 0.5]]


def test_estimated_normals_agree_with_open3d():
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(6)
    u = rng.normal(size=(5000, 3)) * [30, 10, 2]
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(u))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(12))
    ref = np.asarray(pcd.normals)
    ours = estimate_normals(u)
    assert np.median(np.abs(np.einsum("ij,ij->i", ours, ref))) > 0.9999


# --- bad input ---------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [np.zeros((0, 3)), np.zeros((5, 2)), np.full((4, 3), np.nan),
                                 np.array([["a", "b", "c"]])])
def test_bad_positions_raise_input_error(bad):
    with pytest.raises(InputError):
        compute_metrics(bad, np.zeros((3, 3)))
    with pytest.raises(InputError):
        compute_metrics(np.zeros((3, 3)), bad)


def test_bad_peak_and_colour_shape():
    a = _grid(3, 3, 3)
    with pytest.raises(InputError, match="peak"):
        compute_metrics(a, a, peak=0)
    with pytest.raises(InputError, match="colours"):
        compute_metrics(a, a, colours_a=np.zeros((5, 3)), colours_b=np.zeros((27, 3)))


# --- real frames -------------------------------------------------------------------------------

def _loot():
    p = loot_frame(1)
    if p is None:
        pytest.skip("shared loot frames not available")
    return read_ply(p)


def _yuv_float(rgb):
    """pc_error's BT.709 in 0..1 (float32), written out here, not taken from the module."""
    r, g, b = (np.asarray(rgb, float)[:, i] for i in range(3))
    y = (0.2126 * r + 0.7152 * g + 0.0722 * b) / 255
    u = (-0.1146 * r - 0.3854 * g + 0.5 * b) / 255 + 0.5
    v = (0.5 * r - 0.4542 * g - 0.0458 * b) / 255 + 0.5
    return np.stack([y, u, v], 1).astype(np.float32)


def test_loot_frame_quantised_by_two():
    pc = _loot()
    a = pc.positions
    # Voxels of 2 with points at the cell centres: every original point is (±0.5, ±0.5, ±0.5)
    # from its own centre, 0.75 squared, and every other centre is ≥ 1.5 away along some axis.
    cell = np.floor(a / 2.0)
    b = cell * 2.0 + 0.5
    m = compute_metrics(a, b, colours_a=pc.colours, colours_b=pc.colours, point_to_plane=False)
    assert m.a_to_b.d1_mse == 0.75 and m.b_to_a.d1_mse == 0.75
    assert m.d1_psnr == pytest.approx(10 * math.log10(3 * PEAK ** 2 / 0.75), abs=1e-9)
    # A→B colour: each point against its cell's merged colour (dropdups=2: the integer mean,
    # truncated), computed here independently.
    key = (cell[:, 0] * 1024 + cell[:, 1]) * 1024 + cell[:, 2]        # cells are < 512
    _, inv, counts = np.unique(key.astype(np.int64), return_inverse=True, return_counts=True)
    assert m.points_b == len(counts)
    total = np.stack([np.bincount(inv, weights=pc.colours[:, c].astype(float)) for c in range(3)],
                     1)
    mean = np.floor(total / counts[:, None])
    err = (_yuv_float(pc.colours) - _yuv_float(mean)[inv]) * 255.0
    assert m.a_to_b.y_mse == pytest.approx(float((err[:, 0] ** 2).mean()), rel=1e-6)
    assert m.a_to_b.v_mse == pytest.approx(float((err[:, 2] ** 2).mean()), rel=1e-6)


def test_loot_frame_with_noise_and_point_to_plane():
    pc = _loot()
    keep = pc.positions[:, 1] < np.percentile(pc.positions[:, 1], 15)   # a slice, for speed
    a = pc.positions[keep]
    noise = np.random.default_rng(7).uniform(-0.2, 0.2, size=a.shape)
    # |noise| ≤ 0.35 < half the distance to any other noisy point: pairs stay matched.
    m = compute_metrics(a, a + noise)
    # (tolerances: pc_error's float32 coordinates and normals)
    assert m.d1_mse == pytest.approx(float((noise ** 2).sum(1).mean()), rel=1e-5)
    n = estimate_normals(a)
    expect = float((np.einsum("ij,ij->i", noise, n) ** 2).mean())
    assert m.b_to_a.d2_mse == pytest.approx(expect, rel=1e-5)
    assert m.a_to_b.d2_mse == pytest.approx(expect, rel=1e-5)   # one-to-one: same normals


def _anchor(setting):
    sd = shared_dir()
    path = sd / "anchors" / "anchors.csv" if sd else None
    if path is None or not path.exists():
        pytest.skip("shared anchors not available")
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row["codec"].startswith("draco") and row["frame"] == "loot_0001" \
                    and row["setting"] == setting:
                return row
    pytest.skip(f"anchor row {setting!r} missing")


def test_agrees_with_pc_error_on_draco_anchor():
    """pc_error's own figures for Draco -qp 9 on loot_0001; DracoPy makes the same bytes."""
    draco = pytest.importorskip("DracoPy")
    row = _anchor("geometry + colour -qp 9 -cl 7")
    pc = _loot()
    buf = draco.encode(pc.positions.astype(np.float32), quantization_bits=9, compression_level=7,
                       colors=pc.colours)
    assert len(buf) == int(row["bytes"]), "DracoPy no longer reproduces the anchor's stream"
    dec = draco.decode(buf)
    m = compute_metrics(pc.positions, np.asarray(dec.points, np.float64),
                        colours_a=pc.colours, colours_b=np.asarray(dec.colors))
    # D1 and Y do not depend on normals: pc_error's figures to its printed 4 decimals. D2 does,
    # and the anchors' normals are not in the shared data (ours are estimated): 0.05 dB.
    assert m.d1_psnr == pytest.approx(float(row["d1_psnr"]), abs=1e-4)
    assert m.colour_psnr("y") == pytest.approx(float(row["y_psnr"]), abs=1e-4)
    assert m.d2_psnr == pytest.approx(float(row["d2_psnr"]), abs=0.05)


# --- spc-metrics -------------------------------------------------------------------------------

def test_cli_json_and_text(tmp_path, capsys):
    rng = np.random.default_rng(8)
    a = _grid(8, 8, 8)
    ca = rng.integers(0, 250, size=(len(a), 3), dtype=np.uint8)
    write_ply(tmp_path / "a.ply", a, ca)
    write_ply(tmp_path / "b.ply", a + [0.25, 0, 0], ca + np.uint8(2))
    assert spc_metrics([str(tmp_path / "a.ply"), str(tmp_path / "b.ply"), "--colour",
                        "--hausdorff", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("d1_mse", "d1_psnr", "d2_mse", "d2_psnr", "y_psnr", "u_psnr", "v_psnr",
                "hausdorff"):
        assert key in out
    assert out["d1_mse"] == 0.0625 and out["hausdorff"] == 0.0625       # pc_error's: squared
    assert out["hausdorff_distance"] == 0.25
    assert out["y_psnr"] == pytest.approx(10 * math.log10(255 ** 2 / 4), abs=1e-4)
    assert out["u_psnr"] is None or out["u_psnr"] > 100      # None: infinite (strict JSON)
    assert spc_metrics([str(tmp_path / "a.ply"), str(tmp_path / "b.ply"), "--hausdorff"]) == 0
    text = capsys.readouterr().out
    assert "D1 PSNR" in text and "Hausdorff" in text and "Y PSNR" not in text


def test_cli_normals_file(tmp_path, capsys):
    from plyfile import PlyData, PlyElement
    a = _grid(10, 10, 1)
    write_ply(tmp_path / "a.ply", a)
    write_ply(tmp_path / "b.ply", a + [0, 0, 0.3])
    order = np.random.default_rng(9).permutation(len(a))       # another point order
    rec = np.zeros(len(a), dtype=[(c, "f4") for c in ("x", "y", "z", "nx", "ny", "nz")])
    for i, c in enumerate("xyz"):
        rec[c] = a[order, i]
    rec["ny"], rec["nz"] = 0.6, 0.8
    PlyData([PlyElement.describe(rec, "vertex")]).write(str(tmp_path / "n.ply"))
    assert spc_metrics([str(tmp_path / "a.ply"), str(tmp_path / "b.ply"), "--normals",
                        str(tmp_path / "n.ply"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["normals"] == "given"
    assert out["b_to_a"]["d2_mse"] == pytest.approx((0.3 * 0.8) ** 2, rel=1e-6)


def test_cli_errors_are_one_line(tmp_path, capsys):
    write_ply(tmp_path / "a.ply", _grid(3, 3, 3))
    assert spc_metrics([str(tmp_path / "a.ply"), str(tmp_path / "missing.ply")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("spc-metrics: error:") and "\n" not in err
    assert spc_metrics([str(tmp_path / "a.ply"), str(tmp_path / "a.ply"), "--colour"]) == 1
    assert "--colour needs" in capsys.readouterr().err
    (tmp_path / "n.ply").write_text("not a ply")
    assert spc_metrics([str(tmp_path / "a.ply"), str(tmp_path / "a.ply"), "--normals",
                        str(tmp_path / "n.ply")]) == 1
    assert capsys.readouterr().err.startswith("spc-metrics: error:")

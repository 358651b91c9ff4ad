"""Bjøntegaard deltas (properties any correct implementation has), result tables, RD tools."""
import json

import numpy as np
import pytest

from pccodec.bdrate import CurveError, NoOverlapError, bd_psnr, bd_rate, bjontegaard
from pccodec.errors import InputError

RATES = [0.103, 0.321, 0.752, 1.789]          # Draco's loot_0001 anchor points (bpp, D1 dB)
PSNR = [47.07, 53.15, 59.19, 65.22]


def test_identical_curves_give_zero():
    assert bd_rate(RATES, PSNR, RATES, PSNR) == 0.0
    assert bd_psnr(RATES, PSNR, RATES, PSNR) == 0.0


@pytest.mark.parametrize("factor, expect", [(0.5, -50.0), (2.0, 100.0), (0.9, -10.0)])
def test_scaled_rates_give_the_scale(factor, expect):
    got = bd_rate(RATES, PSNR, [r * factor for r in RATES], PSNR)
    assert got == pytest.approx(expect, abs=0.5)
    assert got == pytest.approx(expect, abs=1e-9)      # exact: log-rate moves by a constant


def test_shifted_quality_gives_the_shift():
    assert bd_psnr(RATES, PSNR, RATES, [q + 1.25 for q in PSNR]) == pytest.approx(1.25, abs=1e-9)


def test_log_linear_curve_halved():
    # PSNR = a + b·log10(R): PCHIP reproduces it, so halving the rate costs exactly b·log10(2) dB.
    r = np.array([0.05, 0.1, 0.4, 0.9, 2.0])
    q = 40 + 6.0 * np.log10(r) / np.log10(2)
    assert bd_psnr(r, q, r / 2, q) == pytest.approx(6.0, abs=1e-9)
    assert bd_rate(r, q, r / 2, q) == pytest.approx(-50.0, abs=1e-9)


def test_partial_overlap_uses_common_range():
    # On a log-linear curve any subset interpolates to the same line, so only the range changes.
    r = np.array([0.05, 0.1, 0.4, 0.9, 2.0])
    q = 40 + 6.0 * np.log10(r)
    res = bjontegaard(r, q, r[2:] / 2, q[2:])
    assert res.bd_rate == pytest.approx(-50.0, abs=1e-9)
    assert res.quality_range == (q[2], q[-1])
    assert res.rate_range == pytest.approx((r[2] / 2, r[-1] / 2))


def test_point_order_does_not_matter():
    perm = [2, 0, 3, 1]
    test_r, test_q = [r * 0.7 for r in RATES], [q + 0.3 for q in PSNR]
    a = bjontegaard(RATES, PSNR, test_r, test_q)
    b = bjontegaard([RATES[i] for i in perm], [PSNR[i] for i in perm],
                    [test_r[i] for i in perm], [test_q[i] for i in perm])
    assert a.bd_rate == pytest.approx(b.bd_rate, abs=1e-12)
    assert a.bd_psnr == pytest.approx(b.bd_psnr, abs=1e-12)
    assert a.bd_rate < 0 and a.bd_psnr > 0


def test_non_overlapping_curves_raise():
    with pytest.raises(NoOverlapError, match="do not overlap in quality"):
        bd_rate(RATES, PSNR, RATES, [q + 30 for q in PSNR])
    with pytest.raises(NoOverlapError, match="do not overlap in rate"):
        bd_psnr(RATES, PSNR, [r * 100 for r in RATES], PSNR)


@pytest.mark.parametrize("rates, quality, match", [
    ([1.0], [40.0], "at least 2"),
    ([1.0, 2.0], [40.0, float("inf")], "finite"),
    ([0.0, 2.0], [40.0, 45.0], "positive"),
    ([1.0, 2.0, 3.0], [40.0, 45.0], "rates but"),
    ([1.0, 2.0], [50.0, 50.0], "same quality"),
    ([1.0, 1.0], [50.0, 55.0], "same rate"),
])
def test_bad_curves_raise(rates, quality, match):
    with pytest.raises(CurveError, match=match):
        bd_rate(RATES, PSNR, rates, quality)


def test_one_axis_overlap_gives_the_other_delta_none():
    # Same quality range, rates 100× apart: BD-rate exists (+9900 %), BD-PSNR has no common rate.
    res = bjontegaard(RATES, PSNR, [r * 100 for r in RATES], PSNR)
    assert res.bd_rate == pytest.approx(9900.0, abs=1e-6)
    assert res.bd_psnr is None and res.rate_range is None
    assert any("no BD-PSNR" in n for n in res.notes)
    with pytest.raises(NoOverlapError):
        bjontegaard(RATES, PSNR, [r * 100 for r in RATES], [q + 30 for q in PSNR])


# --- result tables -----------------------------------------------------------------------------

def test_tables_round_trip_and_select(tmp_path):
    from pccodec.metrics.rdtable import curve, read_table, select, write_csv
    rows = [{"codec": "a", "setting": "q 1", "bpp": 0.5, "d1_psnr": 60.0},
            {"codec": "a", "setting": "q 2", "bpp": 1.0, "d1_psnr": float("inf")},
            {"codec": "b", "setting": "q 1", "bpp": 0.25, "d1_psnr": None}]
    write_csv(tmp_path / "t.csv", rows)
    back = read_table(tmp_path / "t.csv")
    assert back[0] == rows[0] and back[1]["d1_psnr"] == float("inf") and back[2]["d1_psnr"] is None
    assert [r["setting"] for r in select(back, "a")] == ["q 1", "q 2"]
    assert [r["codec"] for r in select(back, "setting~1")] == ["a", "b"]
    assert select(back, "codec=a,setting=q 2") == [back[1]]
    rates, quality, dropped = curve(select(back, "a"), "bpp", "d1_psnr")
    assert (rates, quality, dropped) == ([0.5], [60.0], 1)     # the lossless point is left out
    (tmp_path / "t.json").write_text('{"rows": [{"codec": "x", "bpp": "0.1"}]}')
    assert read_table(tmp_path / "t.json") == [{"codec": "x", "bpp": 0.1}]


def test_bad_tables_raise(tmp_path):
    from pccodec.errors import InputError
    from pccodec.metrics.rdtable import read_table
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        read_table(tmp_path / "bad.json")
    (tmp_path / "obj.json").write_text('{"rows": 3}')
    with pytest.raises(InputError, match="list of row objects"):
        read_table(tmp_path / "obj.json")
    with pytest.raises(InputError, match="cannot read"):
        read_table(tmp_path / "missing.csv")


# --- tools/rd_sweep.py, tools/rd_plot.py, tools/bd_rate.py ------------------------------------

def _tools():
    import sys
    from pathlib import Path
    tools = str(Path(__file__).resolve().parent.parent / "tools")
    if tools not in sys.path:
        sys.path.insert(0, tools)
    import bd_rate
    import rd_sweep
    return rd_sweep, bd_rate


def _sphere_frames(folder, count: int, points: int, seed: int):
    """`count` PLY frames of `points` voxels on a sphere (moving by a voxel a frame), coloured."""
    from pccodec.ply import write_ply
    rng = np.random.default_rng(seed)
    folder.mkdir()
    for i in range(count):
        u = rng.normal(size=(points, 3))
        pos = np.round(u / np.linalg.norm(u, axis=1, keepdims=True) * 60 + 100 + i)
        write_ply(folder / f"f{i}.ply", pos, rng.integers(0, 256, (points, 3), dtype=np.uint8))
    return folder


@pytest.fixture
def draco_sweep():
    """(rd_sweep, bd_rate), for sweeps that run Draco and draw plots."""
    pytest.importorskip("DracoPy")
    pytest.importorskip("matplotlib")
    return _tools()


def test_sweep_on_a_ply_folder_with_draco(tmp_path, capsys, draco_sweep):
    rd_sweep, bd_rate = draco_sweep
    frames = _sphere_frames(tmp_path / "frames", 2, 3000, 0)
    out = tmp_path / "out"
    md = tmp_path / "res.md"
    assert rd_sweep.main([str(frames), "-o", str(out), "--no-spc", "--draco-qp", "5,6,7,8",
                          "--draco-voxel", "1,2,4,8", "--quiet", "--json",
                          "--markdown", str(md)]) == 0
    res = json.loads(capsys.readouterr().out)
    rows = {r["setting"].split(" (")[0]: r for r in res["rows"]}
    assert len(rows) == 8 and all(r["frames"] == 2 and r["input_points"] == 6000
                                  for r in rows.values())
    # Draco on the integer grid of voxel size 1 is lossless geometry; coarser grids are not.
    assert rows["grid voxel_size=1"]["d1_psnr"] is None          # inf, null in strict JSON
    assert rows["grid voxel_size=2"]["d1_psnr"] > rows["grid voxel_size=8"]["d1_psnr"] > 30
    assert rows["-qp 8 -cl 7"]["bpp"] > rows["-qp 5 -cl 7"]["bpp"]
    for name in ("rd_table.csv", "rd_table.json", "rd_frames.csv", "bd.json", "rd_d1.png",
                 "rd_y.png"):
        assert (out / name).stat().st_size > 0
    assert "frame_bits.png" not in res and not (out / "frame_bits.png").exists()  # no spc rows
    text = md.read_text()
    assert "tools/rd_sweep.py" in text and "![rd_d1](out/rd_d1.png)" in text
    # The table reads back, and tools/bd_rate.py compares its two Draco curves.
    assert bd_rate.main([str(out / "rd_table.csv"), "--anchor", "curve=draco (-qp)", "--test",
                         "curve=draco (-qp)", "--quality", "d1_psnr,d2_psnr", "--json"]) == 0
    bd = json.loads(capsys.readouterr().out)["results"]
    assert [r["bd_rate_percent"] for r in bd] == [0.0, 0.0]


def test_sweep_errors_are_one_line(tmp_path, capsys):
    rd_sweep, _ = _tools()
    assert rd_sweep.main([str(tmp_path / "nothing"), "-o", str(tmp_path / "o"), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("rd_sweep: error:") and "no such file" in err
    from pccodec.ply import write_ply
    write_ply(tmp_path / "a.ply", np.zeros((4, 3)))
    assert rd_sweep.main([str(tmp_path), "-o", str(tmp_path / "o"), "--points", "voxel_size"]) == 1
    assert "is not KEY=VALUE" in capsys.readouterr().err


def test_parse_points():
    rd_sweep, _ = _tools()
    pts = rd_sweep.parse_points("voxel_size=2,colour=lossy,colour_qp=24; intra_only=true,curve=x")
    assert pts == [{"voxel_size": 2, "colour": "lossy", "colour_qp": 24},
                   {"intra_only": True, "curve": "x"}]
    assert rd_sweep.point_label(pts[1]) == "intra_only=True"
    with pytest.raises(InputError, match="KEY=VALUE"):
        rd_sweep.parse_points("voxel_size")


def test_sweep_survives_a_failing_point_and_reports_a_missing_codec(tmp_path, capsys,
                                                                     monkeypatch):
    pytest.importorskip("DracoPy")
    from pccodec.errors import CorruptStreamError
    from pccodec.ply import write_ply
    rd_sweep, _ = _tools()
    rng = np.random.default_rng(1)
    write_ply(tmp_path / "f.ply", rng.integers(0, 64, (500, 3)).astype(float))
    monkeypatch.setattr(rd_sweep, "_api", lambda: (None, None))

    def broken(*args, **kwargs):
        raise CorruptStreamError("geometry payload ends early", frame=0)
    monkeypatch.setattr(rd_sweep, "run_spc", broken)
    out = tmp_path / "o"
    assert rd_sweep.main([str(tmp_path / "f.ply"), "-o", str(out), "--points", "voxel_size=2",
                          "--draco-qp", "6,7", "--no-d2", "--quiet"]) == 1
    cap = capsys.readouterr()
    assert "warning: operating point 'voxel_size=2' failed: geometry payload" in cap.err
    assert "1 of 1 operating points failed" in cap.err
    assert (out / "rd_table.csv").read_text().count("dracopy") == 3      # 2 qp + 1 grid rows

    def missing():
        raise rd_sweep.CodecUnavailable("pccodec.api cannot be imported (test); run with "
                                        "--no-spc to measure Draco and the anchors only")
    monkeypatch.setattr(rd_sweep, "_api", missing)
    assert rd_sweep.main([str(tmp_path / "f.ply"), "-o", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("rd_sweep: error: pccodec.api cannot be imported") and "\n" not in err


def test_sequence_psnr_is_that_of_the_mean_mse():
    rd_sweep, _ = _tools()
    # a lossless key frame (inf) and two frames at 40 dB: mean MSE is 2/3 of one frame's
    assert rd_sweep._mean_psnr([float("inf"), 40.0, 40.0]) == pytest.approx(
        40.0 + 10 * np.log10(1.5))
    assert rd_sweep._mean_psnr([float("inf")] * 2) == float("inf")
    assert rd_sweep._mean_psnr([30.0, 30.0]) == pytest.approx(30.0)
    assert rd_sweep._mean_psnr([30.0, None]) is None


def test_envelope_keeps_the_best_points():
    from pccodec.bdrate import envelope
    # (2, 30) is beaten by (1, 31); (3, 32) by (3, 33) at the same rate.
    r, q = envelope([4, 2, 1, 3, 3], [34, 30, 31, 32, 33])
    assert r == [1, 3, 4] and q == [31, 33, 34]


def test_bd_rate_tool_envelope_drops_a_dominated_point(tmp_path):
    _, bd_rate = _tools()
    rows = [{"codec": "a", "bpp": b, "d1_psnr": q} for b, q in ((1, 30), (2, 33), (4, 36))]
    rows += [{"codec": "t", "bpp": b, "d1_psnr": q} for b, q in ((0.5, 30), (1, 33), (2, 36))]
    rows.append({"codec": "t", "bpp": 1.9, "d1_psnr": 31})     # a bad setting of the test codec
    table = tmp_path / "t.json"
    table.write_text(json.dumps(rows))
    every = bd_rate.compare(bd_rate.read_table(table), "a", "t", "bpp", "d1_psnr")
    best = bd_rate.compare(bd_rate.read_table(table), "a", "t", "bpp", "d1_psnr", True)
    assert best["test_points"] == 3 and every["test_points"] == 4
    assert abs(best["bd_rate_percent"] + 50.0) < 1e-6
    assert every["bd_rate_percent"] > best["bd_rate_percent"] + 1



FAKE_TMC3 = """#!{python}
# Stands in for MPEG's tmc3: mode 0 keeps every other input point as the "stream" (8 bytes per
# coordinate), mode 1 writes them back as the reconstruction.
import sys
import numpy as np
from pccodec.ply import read_ply, write_ply
opts = dict(a[2:].split("=", 1) for a in sys.argv[1:])
if opts["mode"] == "0":
    assert opts["disableAttributeCoding"] == "1" and float(opts["positionQuantizationScale"]) > 0
    pos = read_ply(opts["uncompressedDataPath"]).positions[::2]
    open(opts["compressedStreamPath"], "wb").write(pos.astype("<f8").tobytes())
else:
    raw = open(opts["compressedStreamPath"], "rb").read()
    write_ply(opts["reconstructedDataPath"], np.frombuffer(raw, "<f8").reshape(-1, 3))
"""


def test_sweep_runs_tmc3_frame_by_frame(tmp_path, capsys):
    import sys
    from pccodec.ply import write_ply
    rd_sweep, _ = _tools()
    tmc3 = tmp_path / "tmc3"
    tmc3.write_text(FAKE_TMC3.format(python=sys.executable))
    tmc3.chmod(0o755)
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(2)
    kept = 0
    for i in range(2):
        pos = np.unique(rng.integers(0, 50, (800 + i, 3)), axis=0) * 1.0
        write_ply(frames / f"f{i}.ply", pos)
        kept += (len(pos) + 1) // 2
    out = tmp_path / "out"
    assert rd_sweep.main([str(frames), "-o", str(out), "--no-spc", "--no-draco", "--no-d2",
                          "--geometry-only", "--tmc3", str(tmc3), "--tmc3-scales", "0.5,0.25",
                          "--quiet", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["setting"] for r in rows] == ["positionQuantizationScale 0.5",
                                            "positionQuantizationScale 0.25"]
    for r in rows:
        assert r["curve"] == "tmc3 geometry (run here)" and r["frames"] == 2
        assert r["bytes"] == 24 * kept                       # the stand-in's streams, summed
        assert 0 < r["d1_psnr"] < 200                        # half the points: lossy
    # a tmc3 that fails gives one line and a non-zero exit
    bad = tmp_path / "bad"
    bad.write_text("#!/bin/sh\necho 'Error: cannot open input' >&2\nexit 3\n")
    bad.chmod(0o755)
    assert rd_sweep.main([str(frames), "-o", str(out), "--no-spc", "--no-draco", "--no-d2",
                          "--tmc3", str(bad), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("rd_sweep: error: tmc3 --mode=0 failed (3)") and "\n" not in err
    assert rd_sweep.main([str(frames), "-o", str(out), "--no-spc", "--tmc3", str(tmc3),
                          "--tmc3-scales", "half", "--quiet"]) == 1
    assert "--tmc3-scales 'half'" in capsys.readouterr().err


def test_sweep_includes_other_codecs_rows_but_not_its_own(tmp_path, capsys, draco_sweep):
    # A re-run of our points takes Draco and TMC13 rows from an earlier table (no tmc3 binary
    # needed), and never an earlier table's rows of our own codec.
    from pccodec.metrics.rdtable import read_table, write_csv
    rd_sweep, _ = draco_sweep
    frames = _sphere_frames(tmp_path / "frames", 1, 2000, 1)
    first = tmp_path / "first"
    assert rd_sweep.main([str(frames), "-o", str(first), "--no-spc", "--draco-qp", "6,8",
                          "--draco-voxel", "", "--geometry-only", "--quiet"]) == 0
    rows = read_table(first / "rd_table.csv")
    tmc3 = [dict(r, codec="tmc3", curve="tmc3 geometry (run here)") for r in rows]
    ours = [dict(rows[0], codec="spc", curve="spc")]
    table = tmp_path / "table.csv"
    write_csv(table, rows + tmc3 + ours, rd_sweep.TABLE_COLUMNS)
    capsys.readouterr()
    assert rd_sweep.main([str(frames), "-o", str(tmp_path / "again"), "--no-spc", "--no-draco",
                          "--include", str(table), "--geometry-only", "--quiet", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert sorted(r["codec"] for r in res["rows"]) == ["dracopy", "dracopy", "tmc3", "tmc3"]
    assert any("4 Draco/TMC13 rows taken from" in n for n in res["notes"])
    # Rows of other frames are refused.
    write_csv(table, [dict(r, input_points=7) for r in tmc3], rd_sweep.TABLE_COLUMNS)
    assert rd_sweep.main([str(frames), "-o", str(tmp_path / "bad"), "--no-spc", "--no-draco",
                          "--include", str(table), "--quiet"]) == 1
    assert "rows are of other frames" in capsys.readouterr().err

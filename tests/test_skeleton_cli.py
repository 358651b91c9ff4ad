"""spc-skeleton: files in, a skeleton file and pictures out, one-line errors."""
import json

import numpy as np
import pytest

from pccodec.cli.spc_skeleton import main
from pccodec.motion.skeleton_io import read_skeleton_json
from pccodec.ply import write_ply
from pccodec.skeleton.capsule_body import sample_body, walk_pose


def write_frames(d, n=3):
    rng = np.random.default_rng(0)
    for k in range(n):
        # Integer voxel coordinates, 2 mm voxels, like a capture.
        pts = np.unique(np.round(sample_body(walk_pose(0.3 * k), 0.012, rng) / 0.002), axis=0)
        write_ply(d / f"frame_{k:04d}.ply", pts + 100)


def test_directory_to_json_and_png(tmp_path, capsys):
    write_frames(tmp_path)
    out = tmp_path / "skel.json"
    rc = main([str(tmp_path), "-o", str(out), "--up", "y", "--units-per-metre", "500",
               "--png", str(tmp_path / "png"), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    seq = read_skeleton_json(out)
    assert seq.positions.shape == (3, 20, 3) and seq.units_per_metre == 500
    assert seq.extra["frames"] == ["frame_0000.ply", "frame_0001.ply", "frame_0002.ply"]
    # Skeleton in the PLY's voxel units: the head is ~1.6 m = 800 voxels above the floor.
    assert 700 < seq.positions[0, 9, 1] - 100 < 900
    assert summary["frames"] == 3 and (tmp_path / "png" / "skeleton_strip_000.png").stat().st_size
    assert summary["png"]
    # The self-check, per frame: a walking body reads well in every frame.
    assert len(summary["self_check"]) == 3 and summary["poor_frames"] == []
    assert summary["unusable_frames"] == [] and summary["up"] == [0.0, 1.0, 0.0]


def test_printf_pattern_and_no_adjust(tmp_path):
    write_frames(tmp_path)
    out = tmp_path / "s.json"
    assert main([str(tmp_path / "frame_%04d.ply"), "--first", "1", "--count", "2", "-o", str(out),
                 "--no-adjust", "-q"]) == 0
    seq = read_skeleton_json(out)
    assert len(seq) == 2 and seq.extra["stage"] == "matched"


def test_errors_are_one_line(tmp_path, capsys):
    assert main([str(tmp_path / "nothing"), "-o", str(tmp_path / "s.json")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("spc-skeleton: error: ") and err.count("\n") == 1
    (tmp_path / "bad.ply").write_text("not a ply\n")
    assert main([str(tmp_path / "bad.ply"), "-o", str(tmp_path / "s.json")]) == 1
    assert capsys.readouterr().err.startswith("spc-skeleton: error: ")
    write_frames(tmp_path, 1)
    assert main([str(tmp_path / "frame_0000.ply"), "-o", str(tmp_path / "s.json"),
                 "--up", "w"]) == 1
    assert "up axis" in capsys.readouterr().err


def test_bench_scales_errors_to_a_1_75_m_body_and_bounds_the_depth_cost(tmp_path, capsys):
    # tools/bench_skeleton.py on a small generated CesiumMan sequence (1.507 m tall).
    import sys
    from pathlib import Path

    from pccodec.synth.sequence import make_sequence
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
    import bench_skeleton

    make_sequence("gltf", out_dir=tmp_path / "cm", frames=4, fps=5.0, bits=9, density=2.0,
                  seed=0, png=False)
    assert bench_skeleton.main(["--seq", str(tmp_path / "cm"), "--depth-floor", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["generated"][0]
    assert 1.45 < r["body_height_m"] < 1.55
    for s in r["stages"].values():
        assert s["error_cm_at_1_75m"] == pytest.approx(s["error_cm"] * 1.75 / r["body_height_m"])
    f = r["depth_floor"]
    # The big head's centre is 8.5 cm deep: keeping joints near the surface costs something,
    # and no rule can cost less than the geometric bound.
    assert f["rule_per_joint_cm"]["Head"] > 3 and f["rule_cm"] >= f["least_cm"] > 0.2

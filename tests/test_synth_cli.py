"""tools/make_sequence.py: options reach make_sequence, errors are one line and exit 1."""
from __future__ import annotations

import importlib.util
import json

import pytest

from pccodec.datasets import REPO_ROOT
from pccodec.motion.skeleton_io import read_skeleton_json


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("make_sequence_tool",
                                                  REPO_ROOT / "tools" / "make_sequence.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cli_writes_sequence_and_json_summary(tool, tmp_path, capsys):
    out = tmp_path / "seq"
    rc = tool.main(["--glb", str(REPO_ROOT / "assets/cesiumman/CesiumMan.glb"), "--frames", "3",
                    "--fps", "6", "--bits", "8", "--density", "1", "--seed", "4", "--no-png",
                    "--fixed-sampling", "-o", str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert [p.split("/")[-1] for p in summary["frames"]] == [
        "frame_0000.ply", "frame_0001.ply", "frame_0002.ply"]
    skel = read_skeleton_json(out / "skeleton.json")
    assert skel.extra["bits"] == 8 and skel.extra["seed"] == 4 and skel.extra["fixed_sampling"]
    assert skel.extra["fps"] == 6.0 and len(skel) == 3
    assert not (out / "preview.png").exists()


def test_cli_error_is_one_line(tool, tmp_path, capsys):
    rc = tool.main(["--bvh", str(tmp_path / "missing.bvh"), "-o", str(tmp_path / "x"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1
    assert err.startswith("make_sequence: error:") and err.count("\n") == 1
    rc = tool.main(["--frames", "100000", "-o", str(tmp_path / "y"), "--quiet"])
    assert rc == 1 and "error" in capsys.readouterr().err

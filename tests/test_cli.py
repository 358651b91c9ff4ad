"""spc-encode / spc-decode / spc-info as a user runs them: help, output, errors, exit codes."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pccodec.cli import spc_decode, spc_encode, spc_info
from pccodec.ply import read_ply, write_ply


def _run(module, *args):
    return subprocess.run([sys.executable, "-m", f"pccodec.cli.{module}", *map(str, args)],
                          capture_output=True, text=True)


@pytest.fixture
def plydir(tmp_path, rng):
    d = tmp_path / "in"
    d.mkdir()
    for i in range(3):
        pos = np.unique(np.round(rng.normal(50, 8, size=(1500, 3))) + i, axis=0)
        write_ply(d / f"cap_{i:04d}.ply", pos, rng.integers(0, 256, pos.shape, dtype=np.uint8))
    return d


@pytest.mark.parametrize("main", [spc_encode.main, spc_decode.main, spc_info.main])
def test_help(main, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "usage:" in out and len(out) > 300


def test_encode_info_decode(plydir, tmp_path, capsys):
    spc = tmp_path / "s.spc"
    assert spc_encode.main([str(plydir), "-o", str(spc), "--intra-only", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 3 and summary["gop"] == ["K", "K", "K"]
    assert summary["bits_per_point"] > 0 and "integers" in summary["grid"]["reason"]

    assert spc_info.main([str(spc), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 3 and info["colour"] == "rgb8"
    assert all(f["geometry_bytes"] > 0 and f["colour_bytes"] > 0 for f in info["frames_detail"])
    assert [f["colour_coding"] for f in info["frames_detail"]] == ["lossless"] * 3
    assert spc_info.main([str(spc)]) == 0
    text = capsys.readouterr().out
    assert "GOP structure: KKK" in text and "geometry" in text and "lossless" in text

    out = tmp_path / "out"
    assert spc_decode.main([str(spc), "-o", str(out), "--quiet"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["cap_0000.ply", "cap_0001.ply", "cap_0002.ply"]
    for n in names:
        a, b = read_ply(plydir / n), read_ply(out / n)
        oa, ob = np.lexsort(a.positions.T), np.lexsort(b.positions.T)
        assert np.array_equal(a.positions[oa], b.positions[ob])
        assert np.array_equal(a.colours[oa], b.colours[ob])


def test_info_names_the_colour_coding(capsys):
    spc = Path(__file__).resolve().parents[1] / "conformance" / "valid" / \
        "v1.2-predicted-lossy-colour.spc"
    assert spc_info.main([str(spc), "--json"]) == 0
    coding = [f["colour_coding"] for f in json.loads(capsys.readouterr().out)["frames_detail"]]
    assert coding == ["raht-mix qp 34/43", "raht-mix qp 34/43 +ref", "raht-mix qp 34/43 +ref"]


def test_decode_range_and_lod(plydir, tmp_path, capsys):
    spc = tmp_path / "s.spc"
    assert spc_encode.main([str(plydir / "cap_%04d.ply"), "--first", "1", "--count", "2",
                            "-o", str(spc), "-q"]) == 0
    out = tmp_path / "o"
    assert spc_decode.main([str(spc), "-o", str(out), "--frames", "1:2", "--max-depth", "3",
                            "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["files"] == ["cap_0002.ply"]
    assert len(read_ply(out / "cap_0002.ply")) <= 8 ** 3


def test_decode_threads_write_the_same_files(plydir, tmp_path):
    spc = tmp_path / "s.spc"
    assert spc_encode.main([str(plydir), "-o", str(spc), "-q", "--gop-threshold", "1"]) == 0
    outs = []
    for threads in ("1", "3"):
        out = tmp_path / f"t{threads}"
        assert spc_decode.main([str(spc), "-o", str(out), "-q", "--threads", threads]) == 0
        outs.append({p.name: p.read_bytes() for p in out.iterdir()})
    assert len(outs[0]) == 3 and outs[0] == outs[1]


@pytest.mark.parametrize("module, args, needle", [
    ("spc_encode", ["{tmp}/nothing", "-o", "{tmp}/x.spc"], "no such file"),
    ("spc_encode", ["{tmp}/bad.ply", "-o", "{tmp}/x.spc"], "not a PLY"),
    ("spc_encode", ["{tmp}/in", "-o", "{tmp}/x.spc", "--bits", "0"], "--bits"),
    ("spc_encode", ["{tmp}/in", "-o", "{tmp}/x.spc", "--reference", "previous", "--tolerance",
                    "1"], "lossless geometry"),
    ("spc_encode", ["{tmp}/in", "-o", "{tmp}/x.spc", "--preset", "lossless", "--tolerance", "2"],
     "keeps geometry and colour lossless"),
    ("spc_encode", ["{tmp}/in", "-o", "{tmp}/x.spc", "--target-bitrate", "5", "--intra-only",
                    "--colour", "lossless"], "nothing to adjust"),
    ("spc_encode", ["{tmp}/in", "-o", "{tmp}/x.spc", "--target-bitrate", "100000",
                    "--geometry-only"], "unreachable target"),
    ("spc_encode", ["{tmp}/in", "-o", "{tmp}/x.spc", "--colour", "lossless", "--colour-qp", "20"],
     "drop --colour-qp"),
    ("spc_decode", ["{tmp}/bad.ply", "-o", "{tmp}/o"], "wrong magic"),
    ("spc_decode", ["{tmp}/missing.spc", "-o", "{tmp}/o"], "cannot open"),
    ("spc_info", ["{tmp}/trunc.spc"], "truncated"),
])
def test_errors_are_one_line(plydir, tmp_path, module, args, needle):
    (tmp_path / "bad.ply").write_bytes(b"hello, world\n")
    spc = tmp_path / "good.spc"
    assert spc_encode.main([str(plydir), "-o", str(spc), "-q", "--intra-only"]) == 0
    (tmp_path / "trunc.spc").write_bytes(spc.read_bytes()[:40])
    r = _run(module, *[a.format(tmp=tmp_path) for a in args])
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{module.replace('_', '-')}: error:")
    assert needle in lines[0] and "Traceback" not in r.stderr


def test_previous_reference_from_the_command_line(plydir, tmp_path, capsys):
    spc = tmp_path / "p.spc"
    assert spc_encode.main([str(plydir), "-o", str(spc), "-q", "--motion", "none",
                            "--gop-threshold", "1", "--reference", "previous"]) == 0
    assert spc_info.main([str(spc), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert "previous-reference" in info["tools"]
    assert [f["ref"] for f in info["frames_detail"]] == [0, 0, 1]



@pytest.mark.parametrize("args, version, blocks, carry", [
    ([], "1.5", True, True),
    (["--context-carry", "off"], "1.3", True, False),
    (["--block-size", "8", "--context-carry", "off"], "1.3", True, False),
    (["--block-motion", "off", "--context-carry", "off"], "1.0", False, False),
    (["--block-motion", "off"], "1.5", False, True)])
def test_block_motion_from_the_command_line(plydir, tmp_path, capsys, args, version, blocks,
                                            carry):
    spc = tmp_path / "b.spc"
    assert spc_encode.main([str(plydir), "-o", str(spc), "-q", "--motion", "none",
                            "--gop-threshold", "1", "--reference", "key", *args]) == 0
    assert spc_info.main([str(spc), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["version"] == version and ("block-motion" in info["tools"]) == blocks
    assert ("context-carry" in info["tools"]) == carry


@pytest.mark.parametrize("args, version, steps", [([], "1.6", True),
                                                  (["--motion-steps", "off"], "1.5", False)])
def test_motion_steps_from_the_command_line(small_walk, tmp_path, capsys, args, version, steps):
    spc = tmp_path / "m.spc"
    assert spc_encode.main([str(small_walk.ply_paths[0].parent), "-o", str(spc), "-q",
                            "--skeleton", str(small_walk.skeleton_path), "--geometry-only",
                            "--gop-threshold", "1", *args]) == 0
    assert spc_info.main([str(spc), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["version"] == version and ("motion-steps" in info["tools"]) == steps


def test_interleaved_reference_from_the_command_line(small_walk, tmp_path, capsys):
    spc = tmp_path / "i.spc"
    assert spc_encode.main([str(small_walk.ply_paths[0].parent), "-o", str(spc), "-q",
                            "--skeleton", str(small_walk.skeleton_path), "--geometry-only",
                            "--gop-threshold", "1", "--reference", "interleaved"]) == 0
    assert spc_info.main([str(spc), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert "interleaved-reference" in info["tools"] and "previous-reference" in info["tools"]
    assert [f["ref"] for f in info["frames_detail"]] == [0, 0, 0, 1]
    assert spc_encode.main([str(small_walk.ply_paths[0].parent), "-o", str(spc), "-q",
                            "--reference", "interleaved", "--tolerance", "1"]) == 1
    assert "lossless" in capsys.readouterr().err

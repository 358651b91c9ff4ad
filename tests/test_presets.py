"""Presets: one table of tool settings, the defaults of every entry point, explicit options
laid over them, contradictions refused, and the choice recorded in the stream."""
import dataclasses
import json

import pytest

import pccodec
from pccodec import presets
from pccodec.cli import spc_encode, spc_info
from pccodec.errors import InputError
from pccodec.sequence_encoder import EncoderOptions


def test_encoder_options_defaults_are_the_balanced_preset():
    opts, bal = EncoderOptions(), presets.PRESETS[presets.DEFAULT_PRESET]
    for f in dataclasses.fields(presets.ToolSettings):
        if hasattr(opts, f.name):
            assert getattr(opts, f.name) == getattr(bal, f.name), f.name


def test_api_takes_every_preset_option_and_leaves_it_to_the_preset():
    import inspect
    from pccodec.api import encode
    params = inspect.signature(encode).parameters
    for name in presets.TOOL_OPTIONS:
        assert params[name].default is None, name


def test_cli_leaves_every_tool_option_to_the_preset():
    a = spc_encode.parser().parse_args(["in", "-o", "x.spc"])
    assert a.preset == presets.DEFAULT_PRESET
    for name in presets.TOOL_OPTIONS:
        assert getattr(a, name, None) is None, name


@pytest.mark.parametrize("name", list(presets.PRESETS))
def test_every_preset_resolves(name):
    r = presets.resolve(name, {}, lossy_geometry=False, lossy_colour=False, target=False)
    assert r.reference == presets.PRESETS[name].reference and r.overridden == ()
    meta = r.metadata()
    assert meta["preset"] == name and set(meta["settings"]) == set(presets.TOOL_OPTIONS)


def test_explicit_options_override_and_are_recorded():
    r = presets.resolve("balanced", {"reference": "key", "max_gop": None, "prune": 4},
                        lossy_geometry=False, lossy_colour=False, target=False)
    assert r.reference == "key" and r.tools.max_gop == 32 and r.overridden == ("reference",)


def test_lossy_geometry_takes_the_presets_lossy_reference():
    r = presets.resolve("fast-decode", {}, lossy_geometry=True, lossy_colour=False, target=False)
    assert r.reference == "key"


@pytest.mark.parametrize("kw, needle", [
    (dict(lossy_geometry=True, lossy_colour=False, target=False), "a tolerance"),
    (dict(lossy_geometry=False, lossy_colour=True, target=False), "lossy colour"),
    (dict(lossy_geometry=False, lossy_colour=False, target=True), "target")])
def test_lossless_preset_refuses_what_would_lose(kw, needle):
    with pytest.raises(InputError, match=needle):
        presets.resolve("lossless", {}, **kw)


def test_unknown_preset_and_option():
    with pytest.raises(InputError, match="unknown preset"):
        presets.preset("fastest")
    with pytest.raises(TypeError):
        presets.resolve("balanced", {"tolerence": 1}, lossy_geometry=False,
                        lossy_colour=False, target=False)


def test_default_stream_uses_the_balanced_reference_and_says_so(small_walk, tmp_path, capsys):
    spc = tmp_path / "d.spc"
    assert spc_encode.main([str(small_walk.ply_paths[0].parent), "-o", str(spc), "--json",
                            "--skeleton", str(small_walk.skeleton_path), "--geometry-only",
                            "--gop-threshold", "1"]) == 0
    s = json.loads(capsys.readouterr().out)["settings"]
    assert s["preset"] == "balanced" and s["overridden"] == ["gop_threshold"]
    assert spc_info.main([str(spc), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert "previous-reference" in info["tools"]
    assert info["written_with"]["preset"] == "balanced"
    assert info["written_with"]["settings"]["reference"] == "previous"
    assert spc_info.main([str(spc)]) == 0
    assert "written with preset balanced (overridden: gop_threshold)" in capsys.readouterr().out
    with pccodec.open(spc) as r:
        assert len(list(r)) == len(small_walk.ply_paths)


def test_a_tolerance_switches_balanced_to_key_references(small_walk, tmp_path):
    s = pccodec.encode(small_walk.ply_paths, tmp_path / "t.spc",
                       skeleton=small_walk.skeleton_path, geometry_only=True, tolerance=1,
                       gop_threshold=1)
    assert s.settings["settings"]["reference"] == "key"
    with pccodec.open(tmp_path / "t.spc") as r:
        assert all(r.frame_info(i)["ref"] == 0 for i in range(len(r)))


def test_progress_bar_shows_the_encoders_status(capsys):
    from pccodec.api import _status
    from pccodec.cli.common import Progress
    status = _status(3, 1.5, 3 * 25_000, (30, 1), None)
    assert status == "2.00 frames/s, 6.00 Mbit/s"
    p = Progress(quiet=False)
    p.enabled = True                    # as on a terminal
    p("encode", 3, 10, status)
    p.close()
    assert "6.00 Mbit/s" in capsys.readouterr().err
    quiet = Progress(quiet=True)
    quiet("encode", 3, 10, status)
    assert quiet._bars == {}

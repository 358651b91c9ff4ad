"""Rate and quality targets on the small walk: the encoder lands on them, records them, and
refuses what it cannot reach or adjust."""
import math

import pytest

import pccodec
from pccodec.errors import InputError
from pccodec.metrics.distortion import compute_metrics
from pccodec.rate_control import TOLERANCES, _interp, _RATIO_FINE


def _encode(walk, path, **kw):
    return pccodec.encode(walk.ply_paths, path, skeleton=walk.skeleton_path, **kw)


def _mbit(summary, fps=30):
    return summary.bytes * 8 * fps / len(summary.reports) / 1e6


def test_colour_bitrate_target_lands_within_five_percent(small_walk, tmp_path):
    lossless = _encode(small_walk, tmp_path / "a.spc", geometry_only=True)
    target = 1.6 * _mbit(lossless)             # room for lossy colour beside the geometry
    s = _encode(small_walk, tmp_path / "b.spc", target_bitrate=target)
    assert abs(_mbit(s) / target - 1) < 0.05
    assert s.rate_control["colour_by"] == "rate" and s.rate_control["geometry_by"] is None
    assert all(1 <= q <= 63 for q in s.rate_control["colour_qps"])
    with pccodec.open(tmp_path / "b.spc") as r:
        assert r.metadata["targets"] == {"bitrate_mbit_per_s": target}
        assert len(list(r)) == 4


def test_geometry_bitrate_target_moves_the_tolerance(small_walk, tmp_path):
    lossless = _encode(small_walk, tmp_path / "a.spc", geometry_only=True)
    target = 0.6 * _mbit(lossless)
    s = _encode(small_walk, tmp_path / "b.spc", geometry_only=True, target_bitrate=target)
    assert s.rate_control["geometry_by"] == "rate"
    assert any(t > 0 for t in s.rate_control["tolerances"])
    # three predicted frames, each a large step in bytes: the ±5 % are over 30 frames
    # (docs/encoder-presets.md); here the last frame cannot make up for the others
    assert abs(_mbit(s) / target - 1) < 0.10


def test_y_target_is_met_on_the_decoded_colours(small_walk, tmp_path):
    s = _encode(small_walk, tmp_path / "y.spc", target_y=34.0)
    inputs = [pccodec.ply.read_ply(p) for p in small_walk.ply_paths]
    mses = []
    with pccodec.open(tmp_path / "y.spc") as r:
        for f, c in zip(r, inputs):
            m = compute_metrics(c.positions, f.positions, colours_a=c.colours,
                                colours_b=f.colours, point_to_plane=False)
            mses.append(m.a_to_b.y_mse)
    y = 10 * math.log10(255 ** 2 / (sum(mses) / len(mses)))
    assert abs(s.rate_control["landed"]["y_db"] - 34.0) < 0.3
    assert abs(y - 34.0) < 0.5          # the input's duplicates merged: not quite the voxels'


def test_d1_target_is_met(small_walk, tmp_path):
    s = _encode(small_walk, tmp_path / "d.spc", geometry_only=True, target_d1=50.0, peak=255)
    inputs = [pccodec.ply.read_ply(p) for p in small_walk.ply_paths]
    with pccodec.open(tmp_path / "d.spc") as r:
        mse = [compute_metrics(c.positions, f.positions, point_to_plane=False).d1_mse
               for f, c in zip(r, inputs)]
    d1 = 10 * math.log10(3 * 255 ** 2 / (sum(mse) / len(mse)))
    # three predicted frames leave the tolerance little room to average out (the 0.3 dB of
    # docs/encoder-presets.md are over 30 frames, tools/bench_rate_control.py)
    assert abs(s.rate_control["landed"]["d1_db"] - d1) < 0.05 and abs(d1 - 50.0) < 1.0


@pytest.mark.parametrize("kw, needle", [
    (dict(target_bitrate=5, intra_only=True, colour="lossless"), "nothing to adjust"),
    (dict(target_bitrate=1e5, geometry_only=True), "unreachable target"),
    (dict(target_bitrate=1e-4, geometry_only=True), "unreachable target"),
    (dict(target_d1=60, intra_only=True), "predicted frames"),
    (dict(target_d1=60, tolerance=1), "drop --tolerance"),
    (dict(target_y=30, geometry_only=True), "needs colour"),
    (dict(target_y=30, colour_qp=20), "--colour-qp"),
    (dict(target_bitrate=5, target_d1=60, target_y=30), "at most two"),
    (dict(target_bitrate=-1), "positive"),
    (dict(preset="lossless", target_bitrate=5), "lossless"),
])
def test_targets_it_cannot_meet_are_errors(small_walk, tmp_path, kw, needle):
    with pytest.raises(InputError, match=needle):
        _encode(small_walk, tmp_path / "x.spc", **kw)


def test_rate_prior_falls_with_the_tolerance():
    ratios = [_interp(_RATIO_FINE, t) for t in TOLERANCES]
    assert all(a > b for a, b in zip(ratios, ratios[1:]))


def test_a_missed_target_says_so_in_one_line_and_in_json(small_walk, tmp_path, monkeypatch,
                                                         capsys):
    import json

    from pccodec import rate_control
    from pccodec.cli import spc_encode
    args = [str(small_walk.ply_paths[0].parent),
            "-o", str(tmp_path / "m.spc"), "--skeleton", str(small_walk.skeleton_path),
            "--intra-only", "--target-bitrate", "2", "--json"]
    assert spc_encode.main(args) == 0
    landed = json.loads(capsys.readouterr().out)
    off = landed["rate_control"]["landed"]["bitrate_off"]
    real = landed["bytes"] * 8 * 30 / 4 / 1e6 / 2 - 1        # the file's own rate
    assert off == pytest.approx(real, abs=1e-9)              # checked on the file, not a count
    if abs(off) <= rate_control.LANDING:
        assert landed["rate_control"]["missed"] == [] and landed["warnings"] == []
    # the same run with no tolerance at all for the landing: any miss must be reported
    monkeypatch.setattr(rate_control, "LANDING", abs(off) / 2)
    assert spc_encode.main(args) == 0
    out, err = capsys.readouterr()
    missed = json.loads(out)["rate_control"]["missed"]
    assert len(missed) == 1 and "missed --target-bitrate 2" in missed[0]
    assert json.loads(out)["warnings"] == missed
    assert [line for line in err.splitlines() if "warning" in line] == [
        f"spc-encode: warning: {missed[0]}"]

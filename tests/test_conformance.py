"""The conformance suite: every frozen stream passes, the runner really catches wrong hashes and
wrong error classes, and the current encoder round-trips every conformance feature."""
import hashlib
import json
import random
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from pccodec import conformance
from pccodec.errors import PccodecError
from pccodec.sequence_decoder import SpcReader

TOOLS = Path(__file__).resolve().parent.parent / "tools"
sys.path.insert(0, str(TOOLS))
import make_conformance as mc  # noqa: E402

ROOT = conformance.DEFAULT_DIR
VALID = sorted((ROOT / "valid").glob("*.json"))
INVALID = sorted((ROOT / "invalid").glob("*.json"))


def test_repository_has_the_streams_the_issue_asks_for():
    names = {p.stem for p in VALID}
    for f in mc.FEATURES:
        assert Path(f.filename).stem in names, f"missing valid stream for {f.name}"
    assert len(INVALID) >= 40


def test_streams_are_labelled_with_their_version():
    # v1.1 streams use colour method 2, so a v1.0 stream must never have been relabelled
    from pccodec.bitstream.syntax import read_file_header
    for p in VALID:
        if "future-minor" in p.stem:
            continue
        major, minor = read_file_header(p.with_suffix(".spc").read_bytes()[:12])
        assert p.stem.startswith(f"v{major}.{minor}-"), p.stem


def test_every_frozen_stream_passes(capsys):
    # Through the command line, as `spc-conformance --json` (what `make test` relies on).
    status = conformance.main([str(ROOT), "--json"])
    out = json.loads(capsys.readouterr().out)
    failed = [f"{r['name']}: {r['message']}" for r in out["results"] if not r["ok"]]
    assert not failed, "\n".join(failed)
    assert status == 0 and out["passed"] == len(VALID) + len(INVALID)
    assert {r["kind"] for r in out["results"]} == {"valid", "invalid"}


def _copy(tmp_path, desc_path: Path, edit) -> Path:
    dst = tmp_path / desc_path.parent.name
    dst.mkdir(exist_ok=True)
    shutil.copy(desc_path.with_suffix(".spc"), dst)
    desc = json.loads(desc_path.read_text())
    edit(desc)
    (dst / desc_path.name).write_text(json.dumps(desc))
    return dst / desc_path.name


def _only_result(tmp_path):
    (r,) = conformance.run(tmp_path)
    return r


def test_runner_fails_on_a_wrong_hash(tmp_path, capsys):
    src = ROOT / "valid" / f"v{mc.VERSION}-colour-lossless.json"

    def edit(d):
        d["frames"][1]["md5"] = hashlib.md5(b"not this frame").hexdigest()
    _copy(tmp_path, src, edit)
    r = _only_result(tmp_path)
    assert not r.ok and "md5" in r.message and "frame 1" in r.message
    assert conformance.main([str(tmp_path), "--quiet"]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_runner_checks_recorded_positions(tmp_path):
    # valid/v1.0-lod-positions records the MD5 of the level-of-detail nodes' input-space
    # positions (docs/bitstream.md §5): a decoder placing them elsewhere fails.
    src = ROOT / "valid" / f"v{mc.VERSION}-lod-positions.json"
    frozen = json.loads(src.read_text())
    assert all("positions_md5" in f for f in frozen["frames"])
    _copy(tmp_path, src, lambda d: None)
    assert _only_result(tmp_path).ok

    def corner(frame):          # the node's first voxel instead of its cube's centre
        return np.asarray(frame.seq.origin) + (frame.voxels << (frame.seq.grid_bits
                                                                 - frame.level)) * frame.seq.voxel_size
    import pccodec.sequence_common as sc
    original = sc.DecodedFrame.positions
    try:
        sc.DecodedFrame.positions = property(corner)
        r = _only_result(tmp_path)
    finally:
        sc.DecodedFrame.positions = original
    assert not r.ok and "positions_md5" in r.message


def test_runner_fails_on_a_wrong_point_count_or_frame_count(tmp_path):
    src = ROOT / "valid" / f"v{mc.VERSION}-several-gops.json"
    _copy(tmp_path, src, lambda d: d["frames"][0].update(points=d["frames"][0]["points"] + 1))
    assert "points" in _only_result(tmp_path).message
    _copy(tmp_path, src, lambda d: d["frames"].pop())
    assert "frames" in _only_result(tmp_path).message


def test_runner_fails_on_a_wrong_error_class(tmp_path):
    src = ROOT / "invalid" / "truncated-payload.json"
    _copy(tmp_path, src, lambda d: d.update(error="LimitExceededError"))
    r = _only_result(tmp_path)
    assert not r.ok and "TruncatedStreamError" in r.message and "LimitExceededError" in r.message


def test_runner_fails_when_an_invalid_stream_decodes(tmp_path):
    valid = ROOT / "valid" / f"v{mc.VERSION}-single-point.json"
    dst = tmp_path / "invalid"
    dst.mkdir()
    shutil.copy(valid.with_suffix(".spc"), dst / "x.spc")
    (dst / "x.json").write_text(json.dumps({"description": "d", "error": "CorruptStreamError"}))
    r = _only_result(tmp_path)
    assert not r.ok and "without error" in r.message


def test_runner_reports_a_crash_instead_of_raising(tmp_path, monkeypatch):
    _copy(tmp_path, ROOT / "invalid" / "bad-crc.json", lambda d: None)

    def boom(*a, **k):
        raise IndexError("decoder bug")
    monkeypatch.setattr(conformance, "decode_everything", boom)
    r = _only_result(tmp_path)
    assert not r.ok and "crashed with IndexError" in r.message


def test_runner_rejects_malformed_descriptions(tmp_path, capsys):
    _copy(tmp_path, ROOT / "invalid" / "bad-crc.json", lambda d: d.update(error="KeyError"))
    assert "bad description" in _only_result(tmp_path).message
    assert conformance.main([str(tmp_path / "nowhere")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("spc-conformance: error:") and "Traceback" not in err


def test_canonical_form_is_morton_ordered_little_endian():
    vox = np.array([[1, 0, 0], [0, 0, 1], [0, 1, 0]])
    col = np.array([[1, 2, 3], [4, 5, 6], [7, 8, 9]], dtype=np.uint8)
    b = conformance.canonical_bytes(vox, col, 1)
    # Morton codes: (0,0,1)=1, (0,1,0)=2, (1,0,0)=4.
    assert b[:12] == bytes([0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0])
    assert b[12:24] == bytes([0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0])
    assert b[-9:] == bytes([4, 5, 6, 7, 8, 9, 1, 2, 3])
    assert conformance.canonical_bytes(vox, None, 1) == b[:36]


# --- round trip with the current encoder --------------------------------------------------
LOSSY = {"colour-lossy", "predicted-tolerance", "colour-lossy-lod", "predicted-lossy-colour",
         "colour-lossy-mix", "predicted-tolerance-blocks", "predicted-previous-lossy-colour",
         "predicted-tolerance-context-carry", "predicted-context-carry-fresh",
         "predicted-tolerance-motion-steps", "predicted-colour-inter"}


def _input_md5s(frames, summary, max_depth):
    """What a lossless decode of `frames` must hash to: the quantised, merged input voxels."""
    from pccodec.api import _as_cloud
    from pccodec.voxelize import merge_duplicates
    grid = summary.grid
    out = []
    for f in frames:
        c = _as_cloud(f)
        vox, col = merge_duplicates(grid.quantise(c.positions), c.colours)
        level = grid.bits
        if max_depth is not None and max_depth < grid.bits:
            vox, col, level = np.unique(vox >> (grid.bits - max_depth), axis=0), None, max_depth
        out.append(hashlib.md5(conformance.canonical_bytes(vox, col, level)).hexdigest())
    return out


@pytest.mark.parametrize("feature", mc.FEATURES, ids=lambda f: f.name)
def test_current_encoder_round_trips(feature, tmp_path):
    import pccodec
    frames, kw = feature.make()
    path = tmp_path / "s.spc"
    summary = pccodec.encode(frames, path, **{k: v for k, v in kw.items() if v is not None})
    data = path.read_bytes()
    if feature.post:
        data = feature.post(data)
    dec = feature.decode
    got = [conformance.frame_md5(f) for f in conformance.decode_frames(data, dec["max_depth"])]
    if not feature.same_frames:
        assert got == [f["md5"] for f in _frozen(feature)["frames"]]
        return
    if feature.name in LOSSY:       # no input to compare with: decoding must be repeatable
        again = conformance.decode_frames(data, dec["max_depth"])
        assert got == [conformance.frame_md5(f) for f in again]
        return
    want = _input_md5s(frames, summary, dec["max_depth"])
    assert got == want
    a, b = dec["frames"] or (0, len(got))
    assert got[a:b] == [f["md5"] for f in _frozen(feature)["frames"]], "frozen input changed?"


def _frozen(feature) -> dict:
    return json.loads((ROOT / "valid" / feature.filename).with_suffix(".json").read_text())


@pytest.mark.parametrize("name", ["several-gops", "random-access"])
def test_random_access_equals_sequential_decode(name):
    path = ROOT / "valid" / f"v{mc.VERSION}-{name}.spc"
    with SpcReader(path) as r:
        seq = [conformance.frame_md5(f) for f in r]
        order = list(range(len(r)))
        random.Random(5).shuffle(order)
        for i in order:
            assert conformance.frame_md5(r[i]) == seq[i], f"frame {i}"


def test_invalid_stream_errors_are_pccodec_errors():
    # Every class the invalid streams name is a PccodecError the CLIs turn into one line.
    import pccodec.errors as e
    for p in INVALID:
        assert issubclass(getattr(e, json.loads(p.read_text())["error"]), PccodecError)


def test_generator_never_rewrites_a_frozen_stream(tmp_path):
    spc = tmp_path / "valid" / "v1.0-x.spc"
    assert mc.write_pair(spc, b"first", {"frames": []}, force=False) == "written"
    assert mc.write_pair(spc, b"second", {"frames": [1]}, force=False) == "kept (frozen)"
    assert spc.read_bytes() == b"first" and json.loads(spc.with_suffix(".json").read_text()) == {
        "frames": []}

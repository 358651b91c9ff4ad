"""Segmented encoding and its join (no cluster): the joined stream is the serial encoder's own
bytes where the two must agree, and the join refuses segments that do not form one stream."""
from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

import pccodec
from pccodec.scaleout.run import encode_segmented
from pccodec.scaleout.segments import plan
from pccodec.scaleout.stream_join import JoinError, join_segments

# Fixed GOPs of 2 frames with the ground-truth skeleton: every GOP decision of the serial
# encoder is then the one segments of 2 make, so the streams must be the same bytes.
FIXED = dict(gop_threshold=1, max_gop=2, threads=1)


def test_plan_cuts_at_every_k_frames():
    assert plan(5, 2) == [(0, 2), (2, 4), (4, 5)]
    assert plan(3, 8) == [(0, 3)]


def test_segments_join_into_the_serial_encoders_stream(tmp_path, small_walk):
    serial, joined = tmp_path / "serial.spc", tmp_path / "joined.spc"
    pccodec.encode(small_walk.ply_paths, serial, skeleton=small_walk.skeleton_path, **FIXED)
    s = encode_segmented(small_walk.ply_paths, joined, segment=2,
                         skeleton=small_walk.skeleton_path, **FIXED)
    assert s.segments == 2 and len(s.reports) == 4
    assert joined.read_bytes() == serial.read_bytes()
    assert s.bytes == serial.stat().st_size
    with pccodec.open(joined) as r:
        assert [r.frame_info(i)["type"] for i in range(len(r))] == ["key", "predicted"] * 2
        assert all(len(f) > 0 for f in r)


def test_segments_of_one_frame_match_intra_only(tmp_path, small_walk):
    serial, joined = tmp_path / "serial.spc", tmp_path / "joined.spc"
    pccodec.encode(small_walk.ply_paths, serial, intra_only=True, colour="lossy")
    encode_segmented(small_walk.ply_paths, joined, segment=1, intra_only=True, colour="lossy")
    assert joined.read_bytes() == serial.read_bytes()


def test_join_refuses_segments_out_of_order_or_damaged(tmp_path, small_walk):
    store = tmp_path / "store"
    encode_segmented(small_walk.ply_paths, tmp_path / "a.spc", segment=2, resume=store,
                     skeleton=small_walk.skeleton_path, **FIXED)
    parts = sorted(store.glob("seg-*.spc"))
    assert len(parts) == 2
    with open(tmp_path / "x.spc", "wb") as f, pytest.raises(JoinError, match="where frame 0"):
        join_segments(parts[::-1], f)
    with open(tmp_path / "x.spc", "wb") as f, pytest.raises(JoinError, match="hold 2 frames"):
        join_segments(parts[:1], f)
    bad = tmp_path / "bad.spc"
    data = bytearray(parts[1].read_bytes())
    data[len(data) // 2] ^= 0x40
    bad.write_bytes(bytes(data))
    with open(tmp_path / "x.spc", "wb") as f, pytest.raises(JoinError, match="damaged"):
        join_segments([parts[0], bad], f)


def test_resume_codes_only_what_the_store_lacks(tmp_path, small_walk):
    store = tmp_path / "store"
    ref = tmp_path / "ref.spc"
    encode_segmented(small_walk.ply_paths, ref, segment=2, resume=store,
                     skeleton=small_walk.skeleton_path, **FIXED)
    (store / "seg-00000002.json").unlink()            # as if stopped before it finished
    out = tmp_path / "again.spc"
    s = encode_segmented(small_walk.ply_paths, out, segment=2, resume=store,
                         skeleton=small_walk.skeleton_path, **FIXED)
    assert (s.reused, [x["first"] for x in s.segment_seconds]) == (1, [2])
    assert out.read_bytes() == ref.read_bytes()
    # other settings do not take the stored segments
    s = encode_segmented(small_walk.ply_paths, out, segment=2, resume=store,
                         skeleton=small_walk.skeleton_path, **{**FIXED, "colour": "lossy"})
    assert s.reused == 0 and out.read_bytes() != ref.read_bytes()


def test_bad_frame_fails_with_its_name_and_leaves_no_output(tmp_path, small_walk):
    src = tmp_path / "in"
    src.mkdir()
    for p in small_walk.ply_paths:
        shutil.copy(p, src)
    bad = sorted(src.glob("*.ply"))[2]
    bad.write_bytes(bad.read_bytes()[:200])             # header cut: truncated body
    out = tmp_path / "o.spc"
    r = subprocess.run([sys.executable, "-m", "pccodec.cli.spc_encode", str(src), "-o", str(out),
                        "--segment", "2", "--intra-only"], capture_output=True, text=True)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and bad.name in lines[0] and lines[0].startswith("spc-encode: error")
    assert list(tmp_path.glob("o.spc*")) == []


def test_dask_is_not_imported_without_workers(tmp_path, small_walk):
    code = ("import sys; from pccodec.cli import spc_encode; "
            f"spc_encode.main([{str(small_walk.ply_paths[0].parent)!r}, '-o', "
            f"{str(tmp_path / 'o.spc')!r}, '--segment', '2', '--intra-only', '-q']); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]"
    assert (tmp_path / "o.spc").stat().st_size > 0

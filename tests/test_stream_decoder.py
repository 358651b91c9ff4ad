"""pccodec.StreamDecoder: bytes fed in any split decode as pccodec.open decodes the whole file.

The conformance suite is the oracle: every valid stream fed in random splits (fixed seeds) gives
the MD5s its description records (with its decode options: level of detail, and random access
through seek()), every invalid one the error class it names."""
import json
import random
from pathlib import Path

import numpy as np
import pytest

import pccodec
from pccodec import errors
from pccodec.bitstream import ids
from pccodec.conformance import DEFAULT_DIR, _decode_options, frame_record
from pccodec.motion.motion_syntax import read_key_skeleton

DESCRIPTIONS = sorted(DEFAULT_DIR.rglob("*.json"))


def _splits(n: int, rng: random.Random) -> list[int]:
    """Piece lengths summing to n: mostly small, some large, so chunk heads and payloads are cut
    everywhere."""
    out = []
    while sum(out) < n:
        out.append(rng.choice([1, 2, 7, 12, 13, 64, 500, 4096, 1 << 20]))
    return out


def _feed(dec: pccodec.StreamDecoder, data: bytes, sizes: list[int]) -> list:
    got, at = [], 0
    for k in sizes:
        dec.feed(data[at:at + k])
        at += k
        got += list(dec.frames_ready())
    return got


def _decode(data: bytes, sizes: list[int], desc: dict, rng: random.Random) -> list:
    max_depth, frames = _decode_options(desc)
    dec = pccodec.StreamDecoder(max_depth=max_depth)
    got = _feed(dec, data, sizes)
    dec.close()
    got += list(dec.frames_ready())
    assert dec.done
    if frames is not None:                 # random access: seek, feed from where it says
        a, b = frames
        off = dec.seek(frame=a)
        got = _feed(dec, data[off:], _splits(len(data) - off, rng))
        dec.close()
        got += list(dec.frames_ready())
        got = got[:b - a]
    return got


@pytest.mark.parametrize("path", DESCRIPTIONS, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_conformance_streams_in_random_splits(path: Path):
    desc = json.loads(path.read_text(encoding="utf-8"))
    data = path.with_suffix(".spc").read_bytes()
    # Invalid streams fail fast: two split patterns each; valid ones decode in full: one.
    for seed in (1, 2) if "error" in desc else (1,):
        rng = random.Random(f"{path.stem}/{seed}")
        sizes = _splits(len(data), rng)
        if "error" in desc:
            with pytest.raises(errors.PccodecError) as e:
                _decode(data, sizes, desc, rng)
            assert type(e.value).__name__ == desc["error"], str(e.value)
        else:
            got = _decode(data, sizes, desc, rng)
            want = desc["frames"]
            assert len(got) == len(want)
            for f, w in zip(got, want):          # what the conformance runner compares
                rec = frame_record(f, "positions_md5" in w)
                assert {k: rec[k] for k in w if k in rec} == {k: w[k] for k in w if k in rec}


@pytest.mark.parametrize("name", ["valid/v1.0-predicted-short", "invalid/truncated-after-frame",
                                  "invalid/truncated-crc"])
def test_one_byte_at_a_time(name: str):
    path = DEFAULT_DIR / f"{name}.json"
    desc = json.loads(path.read_text(encoding="utf-8"))
    data = path.with_suffix(".spc").read_bytes()
    sizes = [1] * len(data)
    if "error" in desc:
        with pytest.raises(getattr(errors, desc["error"])):
            _decode(data, sizes, desc, random.Random(0))
    else:
        got = _decode(data, sizes, desc, random.Random(0))
        assert [frame_record(f)["md5"] for f in got] == [w["md5"] for w in desc["frames"]]


def _stream(name: str = "valid/v1.0-several-gops") -> bytes:
    return (DEFAULT_DIR / f"{name}.spc").read_bytes()


def test_cut_stream_gives_the_frames_before_it_then_a_truncation_error_at_close():
    data = _stream()
    with pccodec.open(data) as r:
        n, index = len(r), r.index
    cut = index[3].offset + index[3].size // 2             # in the middle of frame 3
    dec = pccodec.StreamDecoder()
    got = _feed(dec, data[:cut], _splits(cut, random.Random(5)))
    assert [f.index for f in got] == [0, 1, 2] and n > 4
    assert list(dec.frames_ready()) == []                  # waits for more, does not hang
    with pytest.raises(errors.TruncatedStreamError):
        dec.close()
    with pytest.raises(errors.TruncatedStreamError):       # and stays failed
        list(dec.frames_ready())


def test_close_with_frames_waiting_hands_them_out_before_the_error():
    data = _stream()
    with pccodec.open(data) as r:
        index = r.index
    cut = index[2].offset + 5
    dec = pccodec.StreamDecoder()
    dec.feed(data[:cut])                                   # frames 0 and 1 complete, not taken
    dec.close()
    got = []
    with pytest.raises(errors.TruncatedStreamError):
        for f in dec.frames_ready():
            got.append(f.index)
    assert got == [0, 1]


def test_memory_is_the_unparsed_tail_not_the_file():
    data = _stream()
    with pccodec.open(data) as r:
        biggest = max(e.size for e in r.index)
    dec = pccodec.StreamDecoder()
    held = 0
    for at in range(0, len(data), 100):
        dec.feed(data[at:at + 100])
        list(dec.frames_ready())
        held = max(held, dec.buffered_bytes)
    dec.close()
    assert held <= biggest + 100 + ids.CHUNK_OVERHEAD and held < len(data) // 2


def test_seek_by_time_and_frame_matches_random_access():
    data = _stream()
    with pccodec.open(data) as r:
        want = {i: frame_record(r[i])["md5"] for i in range(len(r))}
        fps, n = r.fps, len(r)
    dec = pccodec.StreamDecoder()
    half = len(data) // 2
    _feed(dec, data[:half], [half])
    with pytest.raises(errors.InputError):                 # not located yet
        dec.seek(frame=n - 1)
    target = dec.frames_located - 2
    with pytest.raises(errors.InputError):                 # later than any located frame
        dec.seek(time=(target + 1.5) / fps)
    off = dec.seek(time=(target + 0.5) / fps)
    got = _feed(dec, data[off:], [333] * (len(data) // 333 + 1))
    dec.close()
    assert [f.index for f in got] == list(range(target, n))
    assert [frame_record(f)["md5"] for f in got] == [want[i] for i in range(target, n)]
    assert got[0].time == pytest.approx(target / fps)
    off = dec.seek(frame=1)                                # after the end: the index is known
    got = _feed(dec, data[off:], [len(data)])
    assert got[0].index == 1 and frame_record(got[0])["md5"] == want[1]


def test_joints_are_the_streams_skeleton():
    data = _stream("valid/v1.0-predicted-skeleton")
    dec = pccodec.StreamDecoder()
    got = _feed(dec, data, [len(data)])
    dec.close()
    with pccodec.open(data) as r:
        key = r.frame_chunks(0)
        seq = r.header
        skel = read_key_skeleton(key.chunks[ids.CHUNK_SKELETON].payload, seq.grid_bits)
    assert got[0].joints.shape == (20, 3)
    np.testing.assert_allclose(got[0].joints, np.asarray(seq.origin) + skel * seq.voxel_size)
    # predicted frames show the key skeleton moved by their bone motion: it follows the body
    moved = [np.abs(f.joints - got[0].joints).max() for f in got[1:]]
    assert all(np.isfinite(m) for m in moved) and max(moved) > 0
    for f in got[1:]:
        lo, hi = f.positions.min(axis=0), f.positions.max(axis=0)
        span = hi - lo
        assert np.all(f.joints >= lo - 0.25 * span) and np.all(f.joints <= hi + 0.25 * span)
    plain = pccodec.StreamDecoder()
    plain.feed(_stream("valid/v1.0-geometry-lossless"))
    assert all(f.joints is None for f in plain.frames_ready())


def test_frame_threads_give_the_same_frames():
    data = _stream("valid/v1.3-predicted-block-motion")
    one, two = pccodec.StreamDecoder(), pccodec.StreamDecoder(threads=2)
    a = _feed(one, data, [700] * (len(data) // 700 + 1))
    b = _feed(two, data, [700] * (len(data) // 700 + 1))
    one.close(), two.close()
    b += list(two.frames_ready())
    assert [frame_record(f)["md5"] for f in a] == [frame_record(f)["md5"] for f in b]
    assert len(a) > 1


def test_misuse_is_an_input_error():
    dec = pccodec.StreamDecoder()
    with pytest.raises(errors.InputError):
        dec.seek(frame=0)
    dec.feed(_stream("valid/v1.0-single-point"))
    dec.close()
    with pytest.raises(errors.InputError):
        dec.feed(b"x")
    with pytest.raises(errors.InputError):
        pccodec.StreamDecoder(threads=0)

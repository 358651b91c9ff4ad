"""Frame threads: decoding several frames at once changes nothing a caller can see — the
frames, their order, which error is raised and when — and a reader abandoned mid-stream does
not hang."""
import json

import pytest

from pccodec import conformance
from pccodec.errors import InputError, PccodecError
from pccodec.sequence_decoder import SpcReader

ROOT = conformance.DEFAULT_DIR
SEVERAL_GOPS = ROOT / "valid" / "v1.0-several-gops.spc"


def test_every_frozen_stream_passes_with_three_frame_threads(capsys):
    # Valid streams to their MD5s (ranges through reader.frames), invalid ones to their error
    # class: frames may finish out of order inside, never outside.
    status = conformance.main([str(ROOT), "--json", "--threads", "3"])
    out = json.loads(capsys.readouterr().out)
    failed = [f"{r['name']}: {r['message']}" for r in out["results"] if not r["ok"]]
    assert not failed, "\n".join(failed)
    assert status == 0


@pytest.mark.parametrize("threads", [2, 5])
def test_ranges_match_a_whole_serial_decode(threads):
    with SpcReader(SEVERAL_GOPS) as r:
        whole = [conformance.frame_md5(f) for f in r]
        types = [r.frame_info(i)["type"] for i in range(len(r))]
    assert "key" in types[1:] and "predicted" in types, "stream must have several GOPs"
    n = len(whole)
    with SpcReader(SEVERAL_GOPS, threads=threads) as r:
        for a, b in [(0, n), (1, n), (n - 2, n), (2, 5), (n - 1, n + 9), (3, 3)]:
            got = [(f.index, conformance.frame_md5(f)) for f in r.frames(a, b)]
            assert got == list(enumerate(whole))[a:b], (a, b)


def _cut(tmp_path, keep: float):
    data = SEVERAL_GOPS.read_bytes()
    p = tmp_path / "cut.spc"
    p.write_bytes(data[:int(len(data) * keep)])
    return p


@pytest.mark.parametrize("keep", [0.35, 0.6, 0.9])
def test_a_cut_stream_fails_at_the_same_frame_with_the_same_error(tmp_path, keep):
    path = _cut(tmp_path, keep)
    outcomes = []
    for threads in (1, 2, 4):
        got = []
        with SpcReader(path, threads=threads) as r:
            with pytest.raises(PccodecError) as e:
                for f in r:
                    got.append(conformance.frame_md5(f))
        outcomes.append((got, type(e.value), str(e.value)))
    assert outcomes[1] == outcomes[0] and outcomes[2] == outcomes[0]
    assert outcomes[0][0], "the cut should leave some frames decodable"


def test_abandoning_an_iteration_returns(tmp_path):
    with SpcReader(SEVERAL_GOPS, threads=3) as r:
        it = iter(r)
        first = next(it)
        it.close()                 # waits for the frames in flight, cancels the rest
        again = next(iter(r))
    assert conformance.frame_md5(first) == conformance.frame_md5(again)


@pytest.mark.parametrize("threads", [0, -1, 65])
def test_thread_count_is_checked(threads):
    with pytest.raises(InputError):
        SpcReader(SEVERAL_GOPS, threads=threads)


@pytest.mark.parametrize("threads", [1, 3])
def test_rejected_streams_leave_no_reference_cycles(threads):
    # A stored stream error must not hold the frames (and arrays) that raised it in a cycle:
    # a decoder fed many bad streams then grows until the garbage collector runs.
    import gc

    from pccodec.sequence_decoder import _Once
    gc.collect()
    gc.disable()
    try:
        for p in sorted((ROOT / "invalid").glob("*.spc"))[:30]:
            try:
                conformance.decode_everything(p, None, threads)
            except PccodecError:
                pass
        gc.set_debug(gc.DEBUG_SAVEALL)
        gc.collect()
        cyclic = [type(o).__name__ for o in gc.garbage
                  if isinstance(o, (_Once, SpcReader, BaseException))]
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
        gc.enable()
    assert not cyclic

"""Hostile input: mutated real streams decode or raise a PccodecError, nothing else; decoding
the invalid conformance streams stays below 200 MiB.

The hypothesis runs are bounded (max_examples) to stay within a minute on 2 busy cores; a
hang aborts the test run with a traceback instead of blocking CI. tools/fuzz/fuzz_decoder.py is
the long-running atheris version.
"""
import faulthandler
import json
import os
import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pccodec import conformance
from pccodec.errors import PccodecError

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
import spc_mutate as sm  # noqa: E402

ROOT = conformance.DEFAULT_DIR
SEEDS = {name: (ROOT / "valid" / f"v1.0-{name}.spc").read_bytes()
         for name in ("predicted-short", "unknown-chunks", "lod-intra", "geometry-coarse-voxel")}
INVALID = sorted((ROOT / "invalid").glob("*.spc"))
HANG_SECONDS = 120
# PCCODEC_FUZZ_EXAMPLES=5000 makes a longer, randomised run by hand; CI runs a fixed 1000.
LONG_RUN = int(os.environ.get("PCCODEC_FUZZ_EXAMPLES", "0"))
SETTINGS = settings(max_examples=LONG_RUN or 1000, deadline=None, derandomize=not LONG_RUN,
                    database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(autouse=True)
def hang_guard():
    faulthandler.dump_traceback_later(HANG_SECONDS, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


def _decode(data: bytes, max_depth=None, threads: int = 1) -> None:
    try:
        conformance.decode_everything(data, max_depth, threads)
    except PccodecError:
        pass          # a typed rejection is the right answer; anything else fails the test


def _chunk_starts(data: bytes) -> list[int]:
    return sm.offsets(*sm.split(data))


@st.composite
def mutated(draw, fix_crc: bool):
    seed = SEEDS[draw(st.sampled_from(sorted(SEEDS)))]
    starts = _chunk_starts(seed)
    data = bytearray(seed)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set", "insert", "delete", "truncate", "length"]))
        n = len(data)
        if n == 0:
            break
        at = draw(st.integers(0, n - 1))
        if op == "flip":
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            data[at] = draw(st.sampled_from([0, 1, 0x7F, 0x80, 0xFF]))
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete":
            del data[at:at + draw(st.integers(1, 64))]
        elif op == "truncate":
            del data[at:]
        else:                      # a chunk-length lie
            s = draw(st.sampled_from([s for s in starts if s + 8 <= n] or [0]))
            if s + 8 > n:
                continue
            lie = draw(st.sampled_from([0, 1, 7, 0xFFFF, 1 << 30, (1 << 30) + 1, 0xFFFFFFFF]))
            struct.pack_into("<I", data, s + 4, lie)
    out = bytes(data)
    return sm.fix_crcs(out) if fix_crc else out


@SETTINGS
@given(mutated(fix_crc=False))
def test_mutated_streams_decode_or_raise_a_pccodec_error(data):
    _decode(data)


@SETTINGS
@given(mutated(fix_crc=True), st.sampled_from([None, 2]))
def test_mutations_past_the_crc_reach_the_payload_decoders_safely(data, max_depth):
    _decode(data, max_depth)


@settings(max_examples=200, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutated(fix_crc=True))
def test_mutated_streams_with_frame_threads(data):
    # Errors raised in worker threads must come out as the same typed errors, in order.
    _decode(data, threads=3)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(st.binary(max_size=300))
def test_random_bytes_after_a_valid_header(tail):
    seed = SEEDS["predicted-short"]
    _decode(seed[:12] + tail)                                   # garbage after the file header
    _decode(sm.fix_crcs(seed[:_chunk_starts(seed)[1]] + tail))  # ... after the sequence header


def test_the_mutator_keeps_crcs_that_the_decoder_accepts():
    # fix_crcs on an intact stream is the identity: the CRC fixing is what the decoder checks.
    for data in SEEDS.values():
        assert sm.fix_crcs(data) == data
        assert sm.join(*sm.split(data), fix_index=True) == data


# --- memory -------------------------------------------------------------------------------
LIMIT = 200 << 20


def _traced_peaks(paths) -> dict[str, int]:
    # tracemalloc sees numpy's buffers, including arrays the numba kernels return.
    conformance.decode_frames(ROOT / "valid" / "v1.0-single-point.spc")   # load the kernels
    peaks = {}
    for p in paths:
        tracemalloc.start()
        try:
            conformance.decode_everything(p)
        except PccodecError:
            pass
        peaks[str(p)] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peaks


RSS_SCRIPT = """
import json, resource, sys
from pccodec import conformance
from pccodec.errors import PccodecError
def rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
conformance.decode_frames(sys.argv[1])          # a valid stream: loads every kernel
base = rss()
worst = {}
for p in sys.argv[2:]:
    try:
        conformance.decode_everything(p)
    except PccodecError:
        pass
    worst[p] = rss()
print(json.dumps({"base": base, "peak": max(worst.values()), "worst": max(worst, key=worst.get)}))
"""


def _rss_growth(paths) -> tuple[int, str]:
    """Peak RSS growth (numba's own allocations included) of a fresh, warmed-up decoder
    process decoding `paths`, measured by the kernel (getrusage)."""
    warm = ROOT / "valid" / "v1.0-predicted-short.spc"
    out = subprocess.run([sys.executable, "-c", RSS_SCRIPT, str(warm), *map(str, paths)],
                         capture_output=True, text=True, timeout=300, check=True)
    r = json.loads(out.stdout)
    return r["peak"] - r["base"], r["worst"]


def test_invalid_streams_peak_below_200_mib():
    peaks = _traced_peaks(INVALID)
    worst = max(peaks, key=peaks.get)
    assert peaks[worst] < LIMIT, f"{worst}: {peaks[worst] / 2**20:.0f} MiB traced"
    # The whole process for the five heaviest (re-decoding all of them would double the time).
    grown, which = _rss_growth(sorted(peaks, key=peaks.get)[-5:])
    assert grown < LIMIT, f"{which} grew the RSS by {grown / 2**20:.0f} MiB"

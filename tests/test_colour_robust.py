"""Hostile colour payloads: only pccodec errors come out, and the decoder stands alone."""
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pccodec.attributes import colour_syntax as cs
from pccodec.attributes.colour_decoder import decode_colours
from pccodec.attributes.colour_encoder import encode_colours
from pccodec.errors import CorruptStreamError, PccodecError

from colour_helpers import shell_cloud

VOX, COL = shell_cloud(11, 300, depth=6, noise=12.0)
PAYLOADS = {"lossless": encode_colours(VOX, COL, 6), "lossy": encode_colours(VOX, COL, 6, qp=30)}


def _decode_or_error(payload, reference=None):
    try:
        out = decode_colours(VOX, payload, 6, reference=reference)
    except PccodecError:
        return None
    assert out.shape == COL.shape and out.dtype == np.uint8
    return out


@pytest.mark.parametrize("kind", sorted(PAYLOADS))
def test_truncated_payloads_raise_or_decode(kind):
    data = PAYLOADS[kind]
    for cut in list(range(0, cs.HEADER_SIZE + 2)) + [len(data) // 2, len(data) - 20]:
        _decode_or_error(data[:cut])
    with pytest.raises(CorruptStreamError):
        decode_colours(VOX, data[:len(data) // 2], 6)


@pytest.mark.parametrize("offset,value", [(0, 9), (1, 7), (2, 5), (3, 1), (4, 3), (5, 1), (6, 0)])
def test_bad_header_fields_are_rejected(offset, value):
    data = bytearray(PAYLOADS["lossless"])
    data[offset] = value
    with pytest.raises(CorruptStreamError):
        decode_colours(VOX, bytes(data), 6)


def test_reference_mode_without_reference_is_rejected():
    near = np.clip(COL.astype(int) + 1, 0, 255).astype(np.uint8)
    data = encode_colours(VOX, COL, 6, reference=near)
    assert cs.read_header(data, len(VOX))[3] != cs.REF_NONE
    with pytest.raises(CorruptStreamError):
        decode_colours(VOX, data, 6)
    with pytest.raises(CorruptStreamError):
        decode_colours(VOX, data, 6, reference=near[:-1])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(sorted(PAYLOADS)), flips=st.lists(
    st.tuples(st.integers(0, 10 ** 6), st.integers(1, 255)), min_size=1, max_size=4))
def test_corrupted_bodies_never_crash(kind, flips):
    data = bytearray(PAYLOADS[kind])
    for pos, x in flips:
        p = cs.HEADER_SIZE + pos % (len(data) - cs.HEADER_SIZE)
        data[p] ^= x
    _decode_or_error(bytes(data))


@pytest.mark.parametrize("fields", [b"", b"\x03", bytes([19, 0]), bytes([0, 19])])
def test_bad_level_fields_are_rejected(fields):
    # depth 6: 18 binary levels; a payload that ends inside the fields is corrupt as well
    header = cs.write_header(cs.METHOD_RAHT_LOD, 30, 36, cs.REF_NONE, len(VOX))
    with pytest.raises(CorruptStreamError):
        decode_colours(VOX, header + fields, 6)


def test_methods_are_legal_only_from_their_minor_version():
    lossy = PAYLOADS["lossy"]
    assert lossy[1] == cs.METHOD_RAHT_MIX
    assert np.array_equal(decode_colours(VOX, lossy, 6, minor=2), decode_colours(VOX, lossy, 6))
    for minor in (0, 1):
        with pytest.raises(CorruptStreamError, match="unknown in a version 1"):
            decode_colours(VOX, lossy, 6, minor=minor)
    method2 = lossy[:1] + bytes([cs.METHOD_RAHT_LOD]) + lossy[2:]
    with pytest.raises(CorruptStreamError, match="version 1.0"):
        decode_colours(VOX, method2, 6, minor=0)


@settings(max_examples=40, deadline=None)
@given(body=st.binary(min_size=0, max_size=64), method=st.sampled_from([0, 1, 2, 3]),
       qp=st.integers(1, 63))
def test_random_bodies_never_crash(body, method, qp):
    header = cs.write_header(method, 0 if method == cs.METHOD_PREDICTIVE else qp,
                             0 if method == cs.METHOD_PREDICTIVE else qp, cs.REF_NONE, len(VOX))
    _decode_or_error(header + body)


def test_decoder_imports_no_encoder_side_modules():
    # numba itself loads a little of scipy when it is installed: count only what comes after it
    code = ("import sys, numba\n"
            "before = set(sys.modules)\n"
            "import pccodec.attributes.colour_decoder\n"
            "bad = [m for m in set(sys.modules) - before\n"
            "       if m.startswith(('scipy', 'open3d', 'trimesh')) or m.endswith('_encoder')]\n"
            "print(sorted(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

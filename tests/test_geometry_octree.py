"""Octree geometry coder: kernels vs plain-Python reference (bit-exact), round trips, levels of
detail, the prediction hook, and hostile payloads."""
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pccodec.datasets import loot_frame
from pccodec.errors import BitstreamError, CorruptStreamError, InputError, LimitExceededError
from pccodec.geometry.octree_common import MAX_POINTS, GeometryState
from pccodec.geometry.octree_decoder import decode_geometry
from pccodec.geometry.octree_encoder import encode_geometry
from pccodec.geometry.reference import RefGeometryState, morton_key, ref_decode, ref_encode


def _cloud(rng, depth, n):
    return np.unique(rng.integers(0, 1 << depth, (n, 3)), axis=0)


def _surface(depth=7, r=40.0, n=4000, seed=0):
    """Voxels of a sphere shell: structured like a real capture, unlike uniform noise."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = (1 << depth) / 2
    return np.unique(np.clip(np.rint(c + r * d), 0, (1 << depth) - 1).astype(np.int64), axis=0)


CASES = [(0, 1), (1, 1), (1, 8), (2, 5), (3, 60), (4, 150), (5, 400), (6, 30)]


@pytest.mark.parametrize("depth,n", CASES)
def test_kernels_match_reference(depth, n):
    rng = np.random.default_rng(depth * 100 + n)
    v = _cloud(rng, depth, n)
    pred = _cloud(rng, depth, n)
    for p in (None, pred):
        payload, order = encode_geometry(v, depth, p)
        assert payload == ref_encode(v, depth, p)
        out = decode_geometry(payload, depth, len(v), prediction=p)
        assert np.array_equal(out, v[order])
        assert ref_decode(payload, depth, len(v), prediction=p) == [tuple(x) for x in out]


def test_kernels_match_reference_on_surfaces():
    # Structured clouds reach context states that uniform noise rarely does.
    v = _surface(depth=6, r=20, n=1500, seed=4)
    pred = _surface(depth=6, r=21, n=1500, seed=5)
    for p in (None, pred, v):
        assert encode_geometry(v, 6, p)[0] == ref_encode(v, 6, p)


def test_carried_state_matches_reference():
    """TOOL_CONTEXT_CARRY: a chain of payloads (intra, then each predicted from the one before)
    where each starts from the state the previous one left, kernels against the reference;
    the decoder, carrying its own state, gets the voxels back, and a fresh state would not."""
    clouds = [_surface(depth=6, r=20 + k * 0.7, n=1500, seed=10 + k) for k in range(4)]
    enc, dec, ref_enc, ref_dec = (GeometryState(), GeometryState(), RefGeometryState(),
                                  RefGeometryState())
    payloads = []
    for k, v in enumerate(clouds):
        p = clouds[k - 1] if k else None
        fresh = k == 2                      # FLAG_FRESH: this one starts from a fresh state
        payload, order = encode_geometry(v, 6, p, state=enc, fresh=fresh)
        assert payload == ref_encode(v, 6, p, state=ref_enc, fresh=fresh)
        assert payload[0] == (1 if p is not None else 0) | (2 if fresh else 0)
        out = decode_geometry(payload, 6, len(v), prediction=p, state=dec)
        assert np.array_equal(out, v[order])
        assert ref_decode(payload, 6, len(v), prediction=p, state=ref_dec) == [tuple(x)
                                                                               for x in out]
        payloads.append(payload)
    assert len(payloads[3]) < len(encode_geometry(clouds[3], 6, clouds[2])[0])
    with pytest.raises(CorruptStreamError):
        decode_geometry(payloads[3], 6, len(clouds[3]), prediction=clouds[2])
    for a, b in ((enc.model, dec.model), (enc.weights, dec.weights), (enc.apm, dec.apm)):
        assert np.array_equal(a, b)
    # a fresh payload is the payload of a fresh state, flag apart
    assert payloads[2][1:] == encode_geometry(clouds[2], 6, clouds[1])[0][1:]
    with pytest.raises(CorruptStreamError, match="fresh"):
        decode_geometry(payloads[2], 6, len(clouds[2]), prediction=clouds[1])
    with pytest.raises(InputError):
        encode_geometry(clouds[2], 6, clouds[1], fresh=True)


def test_kernels_match_reference_on_loot_crop():
    frames = [loot_frame(1), loot_frame(2)]
    if None in frames:
        pytest.skip("shared loot frames not available")
    from pccodec.ply import read_ply
    lo = np.array([480, 560, 480])
    crops = []
    for path in frames:
        v = read_ply(path).positions.astype(np.int64)
        crops.append(v[np.all((v >= lo) & (v < lo + 32), axis=1)] - lo)
    assert encode_geometry(crops[1], 5)[0] == ref_encode(crops[1], 5)
    assert encode_geometry(crops[1], 5, crops[0])[0] == ref_encode(crops[1], 5, crops[0])


def test_order_is_morton_x_major():
    rng = np.random.default_rng(5)
    v = _cloud(rng, 5, 300)
    _, order = encode_geometry(v, 5)
    keys = [morton_key(tuple(x), 5) for x in v[order]]
    assert keys == sorted(keys) and len(set(keys)) == len(keys)
    assert sorted(order.tolist()) == list(range(len(v)))
    # x is the most significant interleaved bit: (1,0,0) sorts after (0,1,1).
    _, o2 = encode_geometry(np.array([[1, 0, 0], [0, 1, 1]]), 1)
    assert o2.tolist() == [1, 0]


def test_empty_cloud():
    payload, order = encode_geometry(np.zeros((0, 3), np.int64), 10)
    assert len(order) == 0
    assert decode_geometry(payload, 10, 0).shape == (0, 3)


@pytest.mark.parametrize("stop", [0, 1, 3, 5, 7])
def test_max_depth_gives_coarse_levels(stop):
    v = _surface()
    payload, _ = encode_geometry(v, 7)
    out = decode_geometry(payload, 7, len(v), max_depth=stop)
    coarse = np.unique(v >> (7 - stop), axis=0)
    expect = sorted(map(tuple, coarse), key=lambda c: morton_key(c, stop))
    assert [tuple(x) for x in out] == expect
    if stop <= 5:
        assert ref_decode(payload, 7, len(v), max_depth=stop) == expect


def test_prediction_costs_bits_only_where_it_differs():
    v = _surface(n=6000)
    intra, order = encode_geometry(v, 7)
    same, _ = encode_geometry(v, 7, prediction=v)
    assert len(same) < 0.15 * len(intra)
    rng = np.random.default_rng(3)
    changed = np.unique(np.concatenate([v[rng.choice(len(v), len(v) - 8, replace=False)],
                                        _cloud(rng, 7, 8)]), axis=0)
    near, o2 = encode_geometry(changed, 7, prediction=v)
    assert len(same) < len(near) < 0.5 * len(intra)
    assert np.array_equal(decode_geometry(near, 7, len(changed), prediction=v), changed[o2])
    # A useless prediction still round-trips.
    junk = _cloud(rng, 7, 2000)
    pj, o3 = encode_geometry(v, 7, prediction=junk)
    assert np.array_equal(decode_geometry(pj, 7, len(v), prediction=junk), v[order])
    assert np.array_equal(o3, order)


def test_prediction_outside_grid_is_dropped_alike():
    v = _surface(depth=6, r=20, n=800)
    pred = np.concatenate([v, [[-3, 5, 5], [64, 0, 0]]])
    payload, order = encode_geometry(v, 6, prediction=pred)
    assert payload == ref_encode(v, 6, pred)
    assert np.array_equal(decode_geometry(payload, 6, len(v), prediction=pred), v[order])


def test_prediction_mismatch_is_reported():
    v = _surface(depth=6, r=20, n=800)
    with_pred, _ = encode_geometry(v, 6, prediction=v)
    intra, _ = encode_geometry(v, 6)
    with pytest.raises(CorruptStreamError):
        decode_geometry(with_pred, 6, len(v))
    with pytest.raises(CorruptStreamError):
        decode_geometry(intra, 6, len(v), prediction=v)


def test_bad_encoder_input():
    with pytest.raises(InputError):
        encode_geometry(np.array([[1, 2, 3], [1, 2, 3]]), 4)           # duplicates
    with pytest.raises(InputError):
        encode_geometry(np.array([[16, 0, 0]]), 4)                    # off the grid
    with pytest.raises(InputError):
        encode_geometry(np.array([[-1, 0, 0]]), 4)
    with pytest.raises(InputError):
        encode_geometry(np.array([[0.5, 0, 0]]), 4)                   # not integer
    with pytest.raises(InputError):
        encode_geometry(np.zeros((4, 2), np.int64), 4)
    with pytest.raises(InputError):
        encode_geometry(np.zeros((1, 3), np.int64), 25)


def test_decoder_limits():
    v = _surface(depth=6, r=20, n=800)
    payload, _ = encode_geometry(v, 6)
    with pytest.raises(LimitExceededError):
        decode_geometry(payload, 25, len(v))
    with pytest.raises(LimitExceededError):
        decode_geometry(payload, 6, MAX_POINTS + 1)
    with pytest.raises(LimitExceededError):
        decode_geometry(payload, 6, len(v), max_depth=7)
    with pytest.raises(CorruptStreamError):
        decode_geometry(payload, 1, 9)                                 # 9 points in 2x2x2
    with pytest.raises(CorruptStreamError):
        decode_geometry(b"", 6, len(v))
    with pytest.raises(CorruptStreamError):
        decode_geometry(bytes([0x80]) + payload[1:], 6, len(v))       # reserved flag
    # Announcing fewer points than coded stops at the first level that overflows.
    with pytest.raises(CorruptStreamError, match="more nodes"):
        decode_geometry(payload, 6, 20)
    with pytest.raises(CorruptStreamError):
        decode_geometry(payload, 6, len(v) + 1)


def test_huge_announcement_with_tiny_payload_stops_early():
    # 2^26 points announced, 20 bytes given: must end as corrupt (overrun), not allocate/hang.
    with pytest.raises(CorruptStreamError):
        decode_geometry(bytes(20), 24, MAX_POINTS)


_FUZZ_V = _surface(depth=6, r=20, n=800, seed=7)
_FUZZ_PAYLOAD = encode_geometry(_FUZZ_V, 6)[0]


@settings(max_examples=60, deadline=None)
@given(flips=st.lists(st.tuples(st.integers(0, len(_FUZZ_PAYLOAD) - 1), st.integers(1, 255)),
                      max_size=4),
       cut=st.integers(0, len(_FUZZ_PAYLOAD)), count_delta=st.integers(-3, 3))
def test_hostile_payloads_raise_only_pccodec_errors(flips, cut, count_delta):
    data = bytearray(_FUZZ_PAYLOAD)
    for pos, x in flips:
        data[pos] ^= x
    data = bytes(data[:cut])
    n = max(0, len(_FUZZ_V) + count_delta)
    try:
        out = decode_geometry(data, 6, n)
    except BitstreamError:
        return
    assert out.shape == (n, 3) and out.min() >= 0 and out.max() < 64


def test_decoder_imports_no_encoder_side_modules():
    # numba itself pulls in a few scipy internals when scipy is installed: only what the
    # decoder adds on top of numpy + numba counts.
    code = ("import sys, numpy, numba\n"
            "base = set(sys.modules)\n"
            "import pccodec.geometry.octree_decoder\n"
            "new = set(sys.modules) - base\n"
            "bad = [m for m in new if m.startswith(('scipy', 'open3d', 'trimesh')) "
            "or m in ('pccodec.geometry.octree_encoder', 'pccodec.geometry.reference')]\n"
            "print(','.join(sorted(bad)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == ""


def test_loot_crop_round_trip():
    path = loot_frame(1)
    if path is None:
        pytest.skip("shared loot frames not available")
    from pccodec.ply import read_ply
    v = read_ply(path).positions.astype(np.int64)
    crop = v[np.all((v >= [450, 500, 450]) & (v < [578, 628, 578]), axis=1)] - [450, 500, 450]
    payload, order = encode_geometry(crop, 7)
    assert np.array_equal(decode_geometry(payload, 7, len(crop)), crop[order])
    assert len(payload) * 8 / len(crop) < 1.5        # a surface, not noise: well under 3 bpp

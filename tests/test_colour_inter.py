"""Inter RAHT (colour ref_mode 3, version 1.7): kernels bit-exact against the plain-Python
reference, the encoder's choice, and the decoder's checks on hostile payloads."""
import numpy as np
import pytest

from pccodec.attributes import colour_common as cc
from pccodec.attributes import colour_syntax as cs
from pccodec.attributes import raht_common as raht
from pccodec.attributes import raht_inter as inter
from pccodec.attributes import raht_mixing as mixing
from pccodec.attributes import reference as ref
from pccodec.attributes.colour_decoder import decode_colours, decode_raht_kernel
from pccodec.attributes.colour_encoder import RDO_LAMBDA, encode_colours, encode_raht_kernel
from pccodec.bitstream import ids
from pccodec.entropy import rangecoder as rc
from pccodec.errors import CorruptStreamError

from colour_helpers import shell_cloud


def _textured(seed, n, depth):
    """A cloud with a texture of 2³ blocks (which neighbours do not predict) and per-voxel noise,
    and a reference with the same texture but its own noise: what a prediction that moved the
    texture to about the right place gives (its coarse coefficients match, its finest do not)."""
    vox, _ = shell_cloud(seed, n, depth=depth, noise=0.0)
    rng = np.random.default_rng(seed + 100)
    blocks = rng.integers(40, 216, size=(1 << (3 * (depth - 1)), 3))
    b = vox >> 1
    tex = blocks[(b[:, 0] << (2 * (depth - 1))) | (b[:, 1] << (depth - 1)) | b[:, 2]]

    def noisy():
        return np.clip(tex + rng.integers(-12, 13, tex.shape), 0, 255).astype(np.uint8)
    return vox, noisy(), noisy()


def _kernel_encode(values, refv, codes, pairs, level_start, sy, sc, skip):
    h, dc = raht.raht_forward(values, pairs)
    href, _ = raht.raht_forward(refv, pairs)
    buf = np.zeros(64 + 12 * len(values), dtype=np.uint8)
    need, mean, chosen = encode_raht_kernel(h, dc, codes, pairs, level_start, sy, sc, skip, True,
                                            True, RDO_LAMBDA, href,
                                            rc.new_model(inter.N_MODEL_RAHT_INTER),
                                            mixing.raht_mixer(), rc.new_encoder_state(), buf)
    assert need <= len(buf)
    return bytes(buf[:need]), mean, chosen, href


@pytest.mark.parametrize("seed", range(3))
def test_inter_kernels_match_reference(seed):
    depth = 5
    vox, col, refc = _textured(seed, 250, depth)
    order, codes = cc.decode_order(vox, depth)
    values = raht.rgb_to_yuv_fixed(cc.in_decode_order(col, order))
    refv = raht.rgb_to_yuv_fixed(cc.in_decode_order(refc, order))
    pairs, level_start = raht.raht_pairs(codes, depth)
    for qp, qpc, skip in ((10, 16, (0, 0, 0)), (34, 40, (2, 5, 5))):
        sy, sc = raht.qp_step(qp), raht.qp_step(qpc)
        body, mean, chosen, href = _kernel_encode(values, refv, codes, pairs, level_start, sy,
                                                  sc, np.array(skip))
        assert href.tolist() == ref.raht_forward(refv.tolist(),
                                                 ref.raht_pairs(codes.tolist(), depth))[0]
        assert chosen.min() >= 0 and chosen.max() <= inter.MAX_WEIGHT
        assert body == ref.encode_raht(values.tolist(), codes.tolist(), depth, sy, sc,
                                       RDO_LAMBDA, skip, cs.METHOD_RAHT_MIX, refv.tolist(),
                                       chosen.tolist())
        out, overrun, ok = decode_raht_kernel(np.frombuffer(body, np.uint8), 0, codes, pairs,
                                              level_start, sy, sc, np.array(skip), True, True,
                                              rc.new_model(inter.N_MODEL_RAHT_INTER),
                                              mixing.raht_mixer(), href)
        assert ok and overrun <= 8
        assert out.tolist() == mean.tolist()
        assert out.tolist() == ref.decode_raht(body, codes.tolist(), depth, sy, sc, skip,
                                               cs.METHOD_RAHT_MIX, refv.tolist())


def test_weights_follow_the_reference():
    """A reference equal to the colours gets weight 8 at every coded level; unrelated
    reference colours get less than 8 at the fine levels, where they would only add noise."""
    depth = 6
    vox, col, _ = _textured(7, 1500, depth)
    order, codes = cc.decode_order(vox, depth)
    values = raht.rgb_to_yuv_fixed(cc.in_decode_order(col, order))
    pairs, level_start = raht.raht_pairs(codes, depth)
    sy = raht.qp_step(28)
    busy = np.diff(level_start) > 0
    _, _, same, _ = _kernel_encode(values, values, codes, pairs, level_start, sy, sy,
                                   np.zeros(3, np.int64))
    assert (same[busy] == inter.MAX_WEIGHT).all()
    other = np.random.default_rng(1).integers(0, 256, col.shape).astype(np.uint8)
    _, _, chosen, _ = _kernel_encode(values, raht.rgb_to_yuv_fixed(other), codes, pairs,
                                     level_start, sy, sy, np.zeros(3, np.int64))
    assert (chosen[:3][busy[:3]] < inter.MAX_WEIGHT).all()


def _y_mse(a, b):
    return float((((a.astype(float) - b) @ [0.2126, 0.7152, 0.0722]) ** 2).mean())


def test_encoder_picks_inter_when_it_pays():
    """Against intra coding of at least its quality (a lower qp), inter RAHT takes under 0.8×
    the bytes; without it (an older stream) the encoder cannot pick it."""
    depth = 8
    vox, col, refc = _textured(3, 6000, depth)
    payload = encode_colours(vox, col, depth, qp=28, reference=refc)
    assert payload[4] == cs.REF_INTER
    mse = _y_mse(decode_colours(vox, payload, depth, reference=refc), col)
    for qp in range(28, 4, -1):
        intra = encode_colours(vox, col, depth, qp=qp)
        if _y_mse(decode_colours(vox, intra, depth), col) <= mse:
            break
    assert len(payload) < 0.8 * len(intra)
    old = encode_colours(vox, col, depth, qp=28, reference=refc, inter_raht=False)
    assert old[4] != cs.REF_INTER


def _inter_payload(depth=6, n=800):
    vox, col, refc = _textured(5, n, depth)
    payload = encode_colours(vox, col, depth, qp=22, reference=refc)
    assert payload[4] == cs.REF_INTER
    return vox, refc, payload


def test_inter_needs_version_1_7_method_3_and_a_reference():
    vox, refc, payload = _inter_payload()
    decode_colours(vox, payload, 6, reference=refc, minor=ids.MINOR_COLOUR_INTER)
    with pytest.raises(CorruptStreamError, match="reference mode 3"):
        decode_colours(vox, payload, 6, reference=refc, minor=ids.MINOR_COLOUR_INTER - 1)
    method2 = payload[:1] + bytes([cs.METHOD_RAHT_LOD]) + payload[2:]
    with pytest.raises(CorruptStreamError, match="reference mode 3"):
        decode_colours(vox, method2, 6, reference=refc)
    with pytest.raises(CorruptStreamError, match="has none"):
        decode_colours(vox, payload, 6)


def test_weight_beyond_eight_is_rejected():
    """A level weight of −1 (d = 9, which the prefix limit still parses) is corrupt."""
    depth = 5
    vox, col, refc = _textured(2, 200, depth)
    order, codes = cc.decode_order(vox, depth)
    values = raht.rgb_to_yuv_fixed(cc.in_decode_order(col, order)).tolist()
    refv = raht.rgb_to_yuv_fixed(cc.in_decode_order(refc, order)).tolist()
    weights = [[-1, 8, 8]] * (3 * depth)
    sy = raht.qp_step(20)
    body = ref.encode_raht(values, codes.tolist(), depth, sy, sy, RDO_LAMBDA, (0, 0, 0),
                           cs.METHOD_RAHT_MIX, refv, weights)
    payload = cs.write_header(cs.METHOD_RAHT_MIX, 20, 20, cs.REF_INTER, len(vox)) \
        + bytes([0, 0]) + body
    with pytest.raises(CorruptStreamError, match="out of range"):
        decode_colours(vox, payload, depth, reference=refc)


def test_residual_past_the_payload_is_rejected():
    vox, refc, payload = _inter_payload()
    with pytest.raises(CorruptStreamError):
        decode_colours(vox, payload[:len(payload) // 2], 6, reference=refc)

"""The logistic mixer and APM kernels against their plain-Python references, bit-exact."""
import numpy as np
from numba import njit

from pccodec.entropy import mixer as mx
from pccodec.entropy.reference import RefApm, RefMixer


@njit(cache=True)
def _run_kernels(p_in, sels, actx, bits, n_sets, apm):
    n, k = p_in.shape
    w = np.full((n_sets, k), mx.W_INIT, dtype=np.int64)
    s = np.zeros(k, np.int64)
    out = np.zeros((n, 2), np.int64)
    for t in range(n):
        for m in range(k):
            s[m] = mx.stretch(p_in[t, m])
        p12 = mx.mix(w, sels[t], s, k)
        pa, knot = mx.apm_refine(apm, actx[t], p12)
        out[t, 0] = p12
        out[t, 1] = pa
        mx.apm_update(apm, actx[t], knot, bits[t])
        mx.mix_update(w, sels[t], s, k, p12, bits[t])
    return out, w


def test_squash_and_stretch_tables():
    assert mx.STRETCH.shape == (4096,)
    assert np.all(np.diff(mx.STRETCH) >= 0)                       # monotone
    for p in range(1, 4096):
        assert mx._squash_py(int(mx.STRETCH[p])) >= p                 # inverse of squash
    for d in range(-2047, 2048, 37):
        assert mx.squash(d) == mx._squash_py(d)
    assert mx.to_p16(0) > 0 and mx.to_p16(4095) < 65536


def test_mixer_and_apm_match_reference():
    rng = np.random.default_rng(11)
    n, k, n_sets, n_apm = 3000, 5, 6, 4
    truth = rng.uniform(0.02, 0.98, size=n)
    bits = (rng.random(n) < truth).astype(np.int64)
    # Inputs of varying quality: some informative, some noise, one saturated.
    p_in = np.empty((n, k), np.int64)
    p_in[:, 0] = np.clip(truth * 65536, 0, 65535)
    p_in[:, 1] = rng.integers(0, 65536, n)
    p_in[:, 2] = np.clip((truth * 0.5 + 0.25) * 65536, 0, 65535)
    p_in[:, 3] = 65535
    p_in[:, 4] = rng.integers(0, 64, n)
    sels = rng.integers(0, n_sets, n)
    actx = rng.integers(0, n_apm, n)
    out, w = _run_kernels(p_in, sels, actx, bits, n_sets, mx.new_apm(n_apm))
    mix, apm = RefMixer(n_sets, k), RefApm(n_apm)
    for t in range(n):
        s = [RefMixer.stretch(int(p)) for p in p_in[t]]
        p12 = mix.mix(int(sels[t]), s)
        pa, knot = apm.refine(int(actx[t]), p12)
        assert (p12, pa) == tuple(out[t]), t
        apm.update(int(actx[t]), knot, int(bits[t]))
        mix.update(int(sels[t]), s, p12, int(bits[t]))
    assert w.tolist() == mix.w
    # The mixer learns: it ends up trusting the informative input more than the noise.
    assert np.all(w[:, 0] > w[:, 1])

"""The spatial-temporal adjustment: its matrices, its well-posedness, what it does to jitter."""
import numpy as np
import pytest

from pccodec.motion.skeleton_model import BETA, PARENTS
from pccodec.skeleton.adjustment import (AdjustParams, adjust, dtd_banded, intra_targets,
                                         second_difference, second_difference_t)


def dense_d(t: int) -> np.ndarray:
    d = np.zeros((t, t))
    for i in range(1, t - 1):
        d[i, i - 1:i + 2] = (-1.0, 2.0, -1.0)
    return d


@pytest.mark.parametrize("t", [3, 4, 7, 30])
def test_operators_match_dense_matrices(t):
    rng = np.random.default_rng(t)
    d = dense_d(t)
    x = rng.normal(size=(t, 5))
    assert np.allclose(second_difference(x), d @ x)
    assert np.allclose(second_difference_t(x), d.T @ x)
    m = d.T @ d
    ab = dtd_banded(t)
    for k in range(3):
        assert np.allclose(ab[2 - k, k:], np.diag(m, k))


def test_dtd_is_singular_but_x_step_is_not():
    # Why the root needs the intra term: D^T D alone cannot be inverted.
    m = dense_d(10).T @ dense_d(10)
    assert np.linalg.matrix_rank(m) == 8
    assert np.linalg.matrix_rank(0.5 * np.eye(10) + 6000 * m) == 10


def test_intra_targets_pull_and_push():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 20, 3))
    z = intra_targets(x, 0.02)
    assert np.array_equal(z[:, 0], x[:, 0])
    for j in range(1, 20):
        p = PARENTS[j]
        before = np.linalg.norm(x[:, j] - x[:, p], axis=-1)
        after = np.linalg.norm(z[:, j] - x[:, p], axis=-1)
        # Along the bone: 2 % shorter (beta = +1) or longer (beta = -1).
        assert np.allclose(after, before * (1 - 0.02 * BETA[j]))


def test_affine_motion_is_kept():
    # Uniform motion has D X = 0 everywhere: nothing to trade off, X = z exactly.
    t = np.arange(12.0)[:, None, None]
    base = np.random.default_rng(2).normal(size=(1, 20, 3))
    x = base + t * np.array([0.01, 0.0, -0.02])
    assert np.allclose(adjust(x), intra_targets(x, 0.02), atol=1e-9)


def test_single_frame_outlier_is_removed():
    t = np.arange(15.0)[:, None, None]
    x = np.zeros((15, 20, 3)) + t * 0.01
    x[7, 4] += 0.1   # one hand, one frame, 17 cm off for a 1.75 m body
    out = adjust(x)
    assert np.abs(out[7, 4] - intra_targets(x, 0.02)[7, 4] + [0.1, 0.1, 0.1]).max() < 0.01
    assert np.abs(adjust(x, AdjustParams(median_prefilter=False))[7, 4] - x[7, 4]).max() < 0.01


def test_short_sequences_and_no_nan():
    x = np.random.default_rng(3).normal(size=(2, 20, 3))
    assert np.allclose(adjust(x), intra_targets(x, 0.02))
    y = adjust(np.random.default_rng(4).normal(size=(5, 20, 3)))
    assert np.all(np.isfinite(y))


def test_jitter_drops_and_track_stays_close():
    rng = np.random.default_rng(5)
    t = np.linspace(0, 2 * np.pi, 40)
    clean = np.zeros((40, 20, 3))
    clean[:, :, 0] = 0.1 * np.sin(t)[:, None]
    clean[:, :, 1] = np.linspace(0, 1, 20)[None, :]
    noisy = clean + rng.normal(scale=0.01, size=clean.shape)
    out = adjust(noisy, AdjustParams())

    def jitter(x):
        return np.linalg.norm(second_difference(x)[1:-1], axis=-1).mean()

    assert jitter(out) < 0.3 * jitter(noisy)
    assert np.linalg.norm(out - clean, axis=-1).mean() < np.linalg.norm(noisy - clean,
                                                                         axis=-1).mean()

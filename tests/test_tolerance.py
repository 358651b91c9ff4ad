"""Lossy predicted geometry's voxel choice: the numba kernel against its plain-Python reference,
and the distance guarantees it gives."""
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pccodec.errors import InputError
from pccodec.geometry.tolerance import (MAX_TOLERANCE, apply_tolerance,
                                        apply_tolerance_reference, ball_offsets)


def _cloud(rng, n, side, lift=0):
    v = np.unique(rng.integers(0, side, size=(n, 3)), axis=0)
    return v + lift


def _case(seed):
    """A target and a prediction that overlaps it, is near it, or misses it, in a small box (so
    ties between equally near voxels are common)."""
    rng = np.random.default_rng(seed)
    target = _cloud(rng, int(rng.integers(20, 250)), int(rng.integers(5, 14)))
    moved = target[rng.random(len(target)) < 0.7] + rng.integers(-2, 3, size=3)
    extra = _cloud(rng, int(rng.integers(0, 60)), 16)
    pred = np.unique(np.clip(np.concatenate([moved, extra]), 0, None), axis=0)
    colours = rng.integers(0, 256, size=(len(target), 3)).astype(np.uint8)
    return target, pred, colours


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("tol", [0.0, 1.0, math.sqrt(2), 1.8, 2.5, 4.0])
@pytest.mark.parametrize("prune", [0, 4])
def test_kernel_matches_reference(seed, tol, prune):
    target, pred, colours = _case(seed)
    got, got_c = apply_tolerance(target, pred, tol, colours, prune)
    want, want_c = apply_tolerance_reference(target, pred, tol, colours, prune)
    assert np.array_equal(got, want)
    assert np.array_equal(got_c, want_c)


@pytest.mark.parametrize("tol", [1.0, 1.8, 3.0])
@pytest.mark.parametrize("prune", [0, 4])
def test_distance_guarantees(rng, tol, prune):
    """Kept prediction within T of the target; every target voxel within T of the result (2T
    when specks are pruned); colours are those of the nearest target voxel."""
    target = _cloud(rng, 4000, 40)
    pred = np.unique(np.clip(target + rng.integers(-3, 4, size=target.shape), 0, None), axis=0)
    colours = rng.integers(0, 256, size=(len(target), 3)).astype(np.uint8)
    out, out_c = apply_tolerance(target, pred, tol, colours, prune)
    assert len(np.unique(out, axis=0)) == len(out)
    d_out, nn = cKDTree(target).query(out)
    from_pred = np.isin(out @ [1 << 42, 1 << 21, 1], pred @ [1 << 42, 1 << 21, 1])
    assert d_out[from_pred].max() <= tol + 1e-9
    assert np.all(d_out[~from_pred] == 0)                  # missed voxels are target voxels
    # a kept voxel's colour is one of its nearest target voxels' (the kernel breaks ties)
    close = np.linalg.norm(target[None, :, :] - out[from_pred][:50, None, :], axis=2)
    for row, c in zip(close, out_c[from_pred][:50]):
        assert any((colours[j] == c).all() for j in np.flatnonzero(row == row.min()))
    bound = 2 * tol if prune else tol
    assert cKDTree(out).query(target)[0].max() <= bound + 1e-9


def test_ball_offsets_order():
    offs = ball_offsets(1.8)
    assert len(offs) == 27 and (offs[0] == 0).all()
    d2 = (offs ** 2).sum(axis=1)
    assert (np.diff(d2) >= 0).all() and d2.max() == 3
    assert len(ball_offsets(0)) == 1 and len(ball_offsets(math.sqrt(2))) == 19


def test_bad_tolerance_is_an_input_error():
    v = np.zeros((1, 3), dtype=np.int64)
    for tol in (-1.0, MAX_TOLERANCE + 0.5, float("nan")):
        with pytest.raises(InputError):
            apply_tolerance(v, v, tol)
    with pytest.raises(InputError):
        apply_tolerance(v - 1, v, 1.0)

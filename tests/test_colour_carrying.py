"""Colour carrying (bitstream.md §5): the numba kernel against the plain-numpy statement."""
import numpy as np
import pytest

from pccodec.morton import morton_codes
from pccodec.attributes.carry import carry_colours, carry_colours_reference


@pytest.mark.parametrize("seed", range(16))
def test_kernel_matches_reference(seed):
    rng = np.random.default_rng(seed)
    side = int(rng.integers(2, 40))
    pred = np.unique(rng.integers(0, side, size=(int(rng.integers(1, 600)), 3)), axis=0)
    target = np.unique(rng.integers(0, side + 3, size=(int(rng.integers(1, 600)), 3)), axis=0)
    if seed % 2:                                   # a decoded frame: Morton order
        target = target[np.argsort(morton_codes(target))]
    else:                                          # any order: the kernel bisects
        target = target[rng.permutation(len(target))]
    if seed % 3 == 0:                              # a prediction out of Morton order
        pred = pred[rng.permutation(len(pred))]
    colours = rng.integers(0, 256, size=pred.shape).astype(np.uint8)
    got = carry_colours(target, pred, colours)
    assert np.array_equal(got, carry_colours_reference(target, pred, colours))


def test_exact_voxel_wins_and_empty_prediction_is_grey():
    pred = np.array([[0, 0, 0], [5, 5, 5], [9, 0, 0]])
    colours = np.array([[1, 1, 1], [2, 2, 2], [3, 3, 3]], dtype=np.uint8)
    target = pred[np.argsort(morton_codes(pred))]
    want = colours[np.argsort(morton_codes(pred))]
    assert np.array_equal(carry_colours(target, pred, colours), want)
    grey = carry_colours(target, pred[:0], colours[:0])
    assert grey.shape == (3, 3) and (grey == 128).all()

"""Fixtures shared across test modules: small generated sequences (no ../shared needed)."""
from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def small_walk(tmp_path_factory):
    """A 4-frame walking MakeHuman body on an 8-bit grid, with colour and its ground-truth
    skeleton, generated from the assets shipped in the repository."""
    from pccodec.synth.sequence import make_sequence
    out = tmp_path_factory.mktemp("walk")
    return make_sequence("makehuman", out_dir=out, frames=4, bits=8, seed=3, png=False)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)

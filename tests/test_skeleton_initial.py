"""Pieces of the initial skeleton (pccodec/skeleton/initial.py) on hand-made inputs."""
import numpy as np

from pccodec.skeleton.initial import _neck_base

TD = 0.01 + 0.02 * np.arange(25)     # ring depths below the top of the head


def test_neck_base_is_where_the_trunk_widens_below_the_neck():
    # Head widest at 0.11, neck narrowest at 0.15, shoulders from 0.19.
    width = np.array([.01, .03, .045, .06, .07, .075, .07, .055, .06, .09, .1, .1, .1,
                      .09, .08, .08, .08, .08, .08, .08, .08, .08, .08, .08, .08])
    d = _neck_base(TD, width)
    assert d is not None and TD[8] < d < TD[9]      # 1.3 × 0.055 is reached between them


def test_narrow_chest_below_the_shoulders_is_not_the_neck():
    # A hunched body: the neck hardly narrows (0.068 after a 0.075 head) and the chest below
    # the arms (0.05 from depth 0.29) is narrower than it. The neck base is still the first
    # widening below the head, not 1.3 × the chest further down.
    width = np.array([.01, .03, .045, .06, .07, .075, .07, .068, .095, .1, .1, .1, .1,
                      .09, .05, .05, .055, .06, .07, .08, .09, .09, .09, .09, .09])
    d = _neck_base(TD, width)
    assert d is not None and TD[7] < d < TD[8], d


def test_no_widening_means_no_neck():
    width = np.linspace(0.01, 0.07, 8).tolist() + [0.07] * 17
    assert _neck_base(TD, np.array(width)) is None

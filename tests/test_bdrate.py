"""Bjøntegaard deltas: properties that hold for any correct implementation."""
import numpy as np
import pytest

from pccodec.bdrate import CurveError, NoOverlapError, bd_psnr, bd_rate, bjontegaard

RATES = [0.103, 0.321, 0.752, 1.789]          # Draco's loot_0001 anchor points (bpp, D1 dB)
PSNR = [47.07, 53.15, 59.19, 65.22]


def test_identical_curves_give_zero():
    assert bd_rate(RATES, PSNR, RATES, PSNR) == 0.0
    assert bd_psnr(RATES, PSNR, RATES, PSNR) == 0.0


@pytest.mark.parametrize("factor, expect", [(0.5, -50.0), (2.0, 100.0), (0.9, -10.0)])
def test_scaled_rates_give_the_scale(factor, expect):
    got = bd_rate(RATES, PSNR, [r * factor for r in RATES], PSNR)
    assert got == pytest.approx(expect, abs=0.5)
    assert got == pytest.approx(expect, abs=1e-9)      # exact: log-rate moves by a constant


def test_shifted_quality_gives_the_shift():
    assert bd_psnr(RATES, PSNR, RATES, [q + 1.25 for q in PSNR]) == pytest.approx(1.25, abs=1e-9)


def test_log_linear_curve_halved():
    # PSNR = a + b·log10(R): PCHIP reproduces it, so halving the rate costs exactly b·log10(2) dB.
    r = np.array([0.05, 0.1, 0.4, 0.9, 2.0])
    q = 40 + 6.0 * np.log10(r) / np.log10(2)
    assert bd_psnr(r, q, r / 2, q) == pytest.approx(6.0, abs=1e-9)
    assert bd_rate(r, q, r / 2, q) == pytest.approx(-50.0, abs=1e-9)


def test_partial_overlap_uses_common_range():
    # On a log-linear curve any subset interpolates to the same line, so only the range changes.
    r = np.array([0.05, 0.1, 0.4, 0.9, 2.0])
    q = 40 + 6.0 * np.log10(r)
    res = bjontegaard(r, q, r[2:] / 2, q[2:])
    assert res.bd_rate == pytest.approx(-50.0, abs=1e-9)
    assert res.quality_range == (q[2], q[-1])
    assert res.rate_range == pytest.approx((r[2] / 2, r[-1] / 2))


def test_point_order_does_not_matter():
    perm = [2, 0, 3, 1]
    test_r, test_q = [r * 0.7 for r in RATES], [q + 0.3 for q in PSNR]
    a = bjontegaard(RATES, PSNR, test_r, test_q)
    b = bjontegaard([RATES[i] for i in perm], [PSNR[i] for i in perm],
                    [test_r[i] for i in perm], [test_q[i] for i in perm])
    assert a.bd_rate == pytest.approx(b.bd_rate, abs=1e-12)
    assert a.bd_psnr == pytest.approx(b.bd_psnr, abs=1e-12)
    assert a.bd_rate < 0 and a.bd_psnr > 0


def test_non_overlapping_curves_raise():
    with pytest.raises(NoOverlapError, match="do not overlap in quality"):
        bd_rate(RATES, PSNR, RATES, [q + 30 for q in PSNR])
    with pytest.raises(NoOverlapError, match="do not overlap in rate"):
        bd_psnr(RATES, PSNR, [r * 100 for r in RATES], PSNR)


@pytest.mark.parametrize("rates, quality, match", [
    ([1.0], [40.0], "at least 2"),
    ([1.0, 2.0], [40.0, float("inf")], "finite"),
    ([0.0, 2.0], [40.0, 45.0], "positive"),
    ([1.0, 2.0, 3.0], [40.0, 45.0], "rates but"),
    ([1.0, 2.0], [50.0, 50.0], "same quality"),
    ([1.0, 1.0], [50.0, 55.0], "same rate"),
])
def test_bad_curves_raise(rates, quality, match):
    with pytest.raises(CurveError, match=match):
        bd_rate(RATES, PSNR, rates, quality)

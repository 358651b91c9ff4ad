"""Bjøntegaard deltas between two rate–distortion curves (encoder/tool side; uses scipy).

BD-rate: the average rate difference, in percent, of the test curve against the anchor over the
quality range both cover; BD-PSNR: the average quality difference in dB over the common rate range.
As in current MPEG/JVET practice each curve is interpolated piecewise-cubically (monotone PCHIP)
with log10(rate) on one axis, instead of the single cubic polynomial of the original VCEG-M33 note;
the interpolants are then integrated exactly over the overlap.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.interpolate import PchipInterpolator

from .errors import InputError


class CurveError(InputError):
    """A curve that Bjøntegaard deltas cannot be computed on (too few points, bad values)."""


class NoOverlapError(CurveError):
    """The two curves do not share a quality (or rate) range to integrate over."""


@dataclass
class BdResult:
    """Both deltas; either is None where the curves do not overlap on that axis."""

    bd_rate: float | None                        # percent; negative = test needs fewer bits
    bd_psnr: float | None                        # dB; positive = test is better
    quality_range: tuple[float, float] | None    # overlap used for BD-rate
    rate_range: tuple[float, float] | None       # overlap used for BD-PSNR (rate units)
    notes: list[str]


def _curve(rates: Sequence[float], quality: Sequence[float], name: str
           ) -> tuple[np.ndarray, np.ndarray]:
    r = np.asarray(rates, dtype=np.float64).ravel()
    q = np.asarray(quality, dtype=np.float64).ravel()
    if r.shape != q.shape:
        raise CurveError(f"{name}: {r.size} rates but {q.size} quality values")
    if r.size < 2:
        raise CurveError(f"{name}: needs at least 2 points, has {r.size} (4 are usual)")
    if not np.all(np.isfinite(q)):
        raise CurveError(f"{name}: quality values must be finite "
                         f"(leave out lossless points, PSNR = inf)")
    if not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise CurveError(f"{name}: rates must be finite and positive")
    for what, v in (("quality", q), ("rate", r)):
        if np.unique(v).size != v.size:
            raise CurveError(f"{name}: two points have the same {what}; cannot interpolate")
    return np.log10(r), q


def _mean_over(x: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float:
    """Mean of the PCHIP interpolant of y(x) over [lo, hi]."""
    order = np.argsort(x)
    f = PchipInterpolator(x[order], y[order]).antiderivative()
    return float((f(hi) - f(lo)) / (hi - lo))


def _overlap(a: np.ndarray, b: np.ndarray, what: str, log: bool = False) -> tuple[float, float]:
    lo, hi = max(a.min(), b.min()), min(a.max(), b.max())
    if not hi > lo:
        show = (lambda v: f"{10.0 ** v:.4g}") if log else (lambda v: f"{v:.4g}")
        raise NoOverlapError(
            f"the curves do not overlap in {what}: anchor spans {show(a.min())}..{show(a.max())}, "
            f"test spans {show(b.min())}..{show(b.max())}")
    return float(lo), float(hi)


def envelope(rates: Sequence[float], quality: Sequence[float]) -> tuple[list[float], list[float]]:
    """The curve's best points, by rate: a point is left out when another has at most its
    rate and at least its quality (one of them strictly). This is the curve of an encoder that
    picks, for each target quality, the cheapest of its settings that reaches it."""
    pts = sorted(zip((float(r) for r in rates), (float(q) for q in quality)),
                 key=lambda p: (p[0], -p[1]))
    out: list[tuple[float, float]] = []
    for r, q in pts:
        if not out or q > out[-1][1]:
            out.append((r, q))
    return [p[0] for p in out], [p[1] for p in out]


def bd_rate(anchor_rates, anchor_quality, test_rates, test_quality) -> float:
    """BD-rate of the test curve against the anchor, in percent (−50 = half the bits)."""
    la, qa = _curve(anchor_rates, anchor_quality, "anchor")
    lt, qt = _curve(test_rates, test_quality, "test")
    lo, hi = _overlap(qa, qt, "quality")
    diff = _mean_over(qt, lt, lo, hi) - _mean_over(qa, la, lo, hi)
    return (10.0 ** diff - 1.0) * 100.0


def bd_psnr(anchor_rates, anchor_quality, test_rates, test_quality) -> float:
    """BD-PSNR of the test curve against the anchor, in dB (positive = better)."""
    la, qa = _curve(anchor_rates, anchor_quality, "anchor")
    lt, qt = _curve(test_rates, test_quality, "test")
    lo, hi = _overlap(la, lt, "rate", log=True)
    return _mean_over(lt, qt, lo, hi) - _mean_over(la, qa, lo, hi)


def bjontegaard(anchor_rates, anchor_quality, test_rates, test_quality) -> BdResult:
    """Both deltas with the ranges they were taken over. Raises NoOverlapError only when the
    curves overlap on neither axis; a delta that cannot be taken is None, with a note."""
    la, qa = _curve(anchor_rates, anchor_quality, "anchor")
    lt, qt = _curve(test_rates, test_quality, "test")
    out = BdResult(None, None, None, None, [])
    try:
        out.quality_range = _overlap(qa, qt, "quality")
        out.bd_rate = bd_rate(anchor_rates, anchor_quality, test_rates, test_quality)
    except NoOverlapError as e:
        out.notes.append(f"no BD-rate: {e}")
    try:
        lo, hi = _overlap(la, lt, "rate", log=True)
        out.rate_range = (10.0 ** lo, 10.0 ** hi)
        out.bd_psnr = bd_psnr(anchor_rates, anchor_quality, test_rates, test_quality)
    except NoOverlapError as e:
        out.notes.append(f"no BD-PSNR: {e}")
    if out.bd_rate is None and out.bd_psnr is None:
        raise NoOverlapError("; ".join(out.notes))
    return out


__all__ = ["BdResult", "CurveError", "NoOverlapError", "bd_psnr", "bd_rate", "bjontegaard",
           "envelope"]

"""Logistic mixing of several binary predictions, in integer arithmetic (numba kernels).

Each input probability (16-bit, from a context model) is mapped to the logistic domain,
`stretch(p) = ln(p / (1 - p))` in 1/256 units clamped to +-2047, the stretched values are
combined with adaptive weights, and the sum is mapped back with `squash`. After the bit is
known, each weight moves along its input in proportion to the prediction error (online
gradient descent on coding cost). Everything is integer with a fixed order, so any decoder
reproduces it exactly. Reference: `reference.RefMixer`. Normative text: docs/geometry-coding.md.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .model_common import PROB_MAX, PROB_MIN

# squash at logit (k - 16) / 2 for k = 0..32, as 12-bit probabilities: 4096 / (1 + e^-x).
SQUASH_KNOTS = np.array([1, 2, 4, 6, 10, 17, 27, 45, 74, 120, 194, 311, 488, 747, 1102, 1546,
                         2048, 2550, 2994, 3349, 3608, 3785, 3902, 3976, 4022, 4051, 4069,
                         4079, 4086, 4090, 4092, 4094, 4095], dtype=np.int64)
STRETCH_MAX = 2047
W_SHIFT = 16              # weights are 16.16 fixed point
W_INIT = 19661            # 0.3: a fresh mixer averages its inputs, slightly damped
LR_SHIFT = 11             # weight step = (stretch * error) >> LR_SHIFT


def _squash_py(d: int) -> int:
    """12-bit probability of logit d/256 (linear interpolation between the knots)."""
    if d > STRETCH_MAX:
        return 4095
    if d < -STRETCH_MAX:
        return 1
    w = d & 127
    k = (d >> 7) + 16
    return int((SQUASH_KNOTS[k] * (128 - w) + SQUASH_KNOTS[k + 1] * w + 64) >> 7)


def _make_stretch() -> np.ndarray:
    """STRETCH[p12] = the smallest d in -2047..2047 with squash(d) >= p12 (squash's inverse)."""
    t = np.empty(4096, dtype=np.int64)
    d = -STRETCH_MAX
    for p in range(4096):
        while d < STRETCH_MAX and _squash_py(d) < p:
            d += 1
        t[p] = d
    return t


STRETCH = _make_stretch()


@njit(cache=True, inline="always")
def squash(d):
    if d > STRETCH_MAX:
        return 4095
    if d < -STRETCH_MAX:
        return 1
    w = d & 127
    k = (d >> 7) + 16
    return (SQUASH_KNOTS[k] * (128 - w) + SQUASH_KNOTS[k + 1] * w + 64) >> 7


@njit(cache=True, inline="always")
def stretch(p16):
    """Logistic-domain value of a 16-bit probability."""
    return STRETCH[p16 >> 4]


def new_mixer(n_sets: int, n_inputs: int) -> np.ndarray:
    """Weight sets (one row per selector value), every weight at W_INIT."""
    return np.full((n_sets, n_inputs), W_INIT, dtype=np.int64)


@njit(cache=True, inline="always")
def mix(weights, sel, s, n):
    """Mixed 12-bit probability of inputs s[0:n] with weight set `sel`."""
    dot = 0
    for m in range(n):
        dot += weights[sel, m] * s[m]
    dot >>= W_SHIFT
    if dot > STRETCH_MAX:
        dot = STRETCH_MAX
    elif dot < -STRETCH_MAX:
        dot = -STRETCH_MAX
    return squash(dot)


@njit(cache=True, inline="always")
def mix_update(weights, sel, s, n, p12, bit):
    err = (bit << 12) - p12
    for m in range(n):
        weights[sel, m] += (s[m] * err) >> LR_SHIFT


@njit(cache=True, inline="always")
def to_p16(p12):
    """A mixed 12-bit probability as the range coder's 16-bit one, inside its clamp."""
    p = p12 << 4
    if p < PROB_MIN:
        return PROB_MIN
    if p > PROB_MAX:
        return PROB_MAX
    return p


# --- adaptive probability map (secondary estimation) ---------------------------------------
# A table per small context maps the mixed probability, at 33 knots of its stretched value,
# to a refined one (16-bit); the output interpolates between the two nearest knots and the
# nearer knot learns the coded bit.
APM_RATE = 7


def new_apm(n_contexts: int) -> np.ndarray:
    """APM tables, every knot at the identity map. uint16 holds every value a knot can take
    (updates move it toward 0 or 65536 without reaching 65536) in half the memory of int32."""
    row = np.array([_squash_py((k - 16) * 128) * 16 for k in range(33)], dtype=np.uint16)
    return np.broadcast_to(row, (n_contexts, 33)).copy()


@njit(cache=True, inline="always")
def apm_refine(table, c, p12):
    """Refined 16-bit probability and the knot that will learn (returned for apm_update)."""
    s = STRETCH[p12] + 2048
    lo = s >> 7
    w = s & 127
    p = (table[c, lo] * (128 - w) + table[c, lo + 1] * w) >> 7
    return p, lo + (w >> 6)


@njit(cache=True, inline="always")
def apm_update(table, c, knot, bit):
    table[c, knot] += ((bit << 16) - table[c, knot]) >> APM_RATE

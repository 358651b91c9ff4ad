"""Spatial–temporal consistency adjustment (STC section 3.4; encoder side).

Model, per coordinate k and joint j, over T frames (X is T×20):

    min  ||D X||_0  +  alpha * sum_j || X_j - z_j ||^2,
    z_j = X_init,j + beta_j * eps * (X_init,parent(j) - X_init,j)

D is the second temporal difference (rows 2..T-1; first and last rows zero). It is solved by
splitting Y = D X with a growing penalty lambda, alternating

    X-step:  (alpha I + lambda D^T D) X = alpha Z + lambda D^T Y
    Y-step:  Y = D X where |D X| >= 1/sqrt(lambda), else 0 (hard threshold: the exact
             minimiser of ||Y||_0 + lambda ||Y - D X||^2 entry by entry).

What differs from the published updates, and why:
- The root (CShoulder) gets the same intra-frame term (with z = X_init): the paper's
  (D^T D)^-1 does not exist (D^T D has the linear functions in its null space), so its root
  update is undefined; with alpha > 0 every X-step matrix is positive definite.
- The threshold acts on |D X|, so large negative second differences are kept too.
- z_j for beta = -1 is (1 + eps) X_j - eps X_parent: pushed away from the parent. The
  printed (1 - eps) X_j - eps X_parent has weights summing to 1 - 2 eps, which moves the
  joint toward the coordinate origin instead and depends on where the origin is.
- Outliers first. The l0 term keeps large second differences, so a single-frame outlier (a
  wrist found on the wrong side for one frame) survives the adjustment untouched. Each
  coordinate's track is first replaced by the median of each frame and its neighbours, the
  "median representation" the paper motivates D with; then the model runs as above.
- Units. One l0 count weighs as much as alpha * delta^2 for a deviation delta = 1.4 units,
  and the last threshold is 1/sqrt(6000) = 0.013 units. With the body height = 1 (the
  paper's "unit box") every real motion is far below both, and the model flattens each
  trajectory into a straight line (a synthetic walk: 7 cm error from 1.4 cm of noise). The
  model is solved with the body height = `height_units` = 200 (one unit = 8.75 mm for a
  1.75 m body), which keeps most walking motion and removes centimetre jitter; the
  measurements behind this choice are in docs/skeleton-extraction.md.
Every X-step shares one pentadiagonal matrix, solved banded in O(T) for all 60 columns.
Input and output are normalised coordinates (1 = body height).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solveh_banded

from ..motion.skeleton_model import BETA, PARENTS


@dataclass
class AdjustParams:
    alpha: float = 0.5
    eps: float = 0.02
    lam0: float = 0.001
    mu: float = 2.0
    lam_max: float = 6000.0
    iterations: int = 300
    # The body height in the units the model is solved in (see the module notes).
    height_units: float = 200.0
    median_prefilter: bool = True


def second_difference(x: np.ndarray) -> np.ndarray:
    """D x along axis 0: rows 1..T-2 hold x[t-1] - 2 x[t] + x[t+1] (times -1), ends zero."""
    out = np.zeros_like(x)
    if len(x) >= 3:
        out[1:-1] = 2 * x[1:-1] - x[:-2] - x[2:]
    return out


def dtd_banded(t: int) -> np.ndarray:
    """D^T D in scipy's upper banded form: rows = 2nd superdiagonal, 1st, main diagonal."""
    coef = np.array([-1.0, 2.0, -1.0])
    ab = np.zeros((3, t))
    for a in range(3):
        for b in range(a, 3):
            # Row i of D touches columns i-1, i, i+1 for i = 1..t-2.
            cols = np.arange(1, t - 1) + b - 1
            np.add.at(ab[2 - (b - a)], cols, coef[a] * coef[b])
    return ab


def intra_targets(x_init: np.ndarray, eps: float) -> np.ndarray:
    """z for every joint (F×20×3); the root keeps its initial position."""
    par = np.array(PARENTS)
    beta = np.array(BETA, dtype=np.float64)
    z = x_init.copy()
    nz = par >= 0
    z[:, nz] += (beta[nz] * eps)[None, :, None] * (x_init[:, par[nz]] - x_init[:, nz])
    return z


def adjust(x_init: np.ndarray, p: AdjustParams | None = None) -> np.ndarray:
    """Adjusted joints (F×20×3) from matched initial joints (F×20×3, normalised units)."""
    p = p or AdjustParams()
    x_init = np.asarray(x_init, dtype=np.float64)
    if p.median_prefilter:
        x_init = median3(x_init)
    x_init = x_init * p.height_units
    t = len(x_init)
    z = intra_targets(x_init, p.eps).reshape(t, -1)
    if t < 3:
        return z.reshape(x_init.shape) / p.height_units
    dtd = dtd_banded(t)
    y = np.zeros_like(z)
    lam = p.lam0
    x = z
    for _ in range(p.iterations):
        ab = lam * dtd
        ab[2] += p.alpha
        x = solveh_banded(ab, p.alpha * z + lam * second_difference_t(y))
        dx = second_difference(x)
        y = np.where(np.abs(dx) >= 1.0 / np.sqrt(lam), dx, 0.0)
        lam = min(p.mu * lam, p.lam_max)
    return x.reshape(x_init.shape) / p.height_units


def median3(x: np.ndarray) -> np.ndarray:
    """Per coordinate, the median of each frame and its two neighbours. An end frame has one
    neighbour; the other is extrapolated from the next two frames (2 x1 - x2)."""
    x = np.asarray(x, dtype=np.float64)
    out = x.copy()
    if len(x) >= 3:
        out[1:-1] = np.median(np.stack([x[:-2], x[1:-1], x[2:]]), axis=0)
        out[0] = np.median(np.stack([x[0], x[1], 2 * x[1] - x[2]]), axis=0)
        out[-1] = np.median(np.stack([x[-1], x[-2], 2 * x[-2] - x[-3]]), axis=0)
    return out


def second_difference_t(y: np.ndarray) -> np.ndarray:
    """D^T y: the transpose of second_difference."""
    out = np.zeros_like(y)
    if len(y) >= 3:
        r = y[1:-1]
        out[:-2] -= r
        out[1:-1] += 2 * r
        out[2:] -= r
    return out


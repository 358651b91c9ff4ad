"""Point-cloud distortion the way MPEG's pc_error computes it (D1, D2, colour PSNR, Hausdorff).

A is the reference (the original), B the cloud under test (the decoded one). Each direction X→Y
takes every point of X, finds its nearest point(s) in Y and averages an error over the points of X;
the symmetric ("final") value is the worse direction. See docs/metrics.md for the definitions.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from .colour import rgb_to_yuv_bt709
from .duplicates import merge_duplicates
from .normals import NORMAL_NEIGHBOURS, estimate_normals, transfer_normals

DEFAULT_PEAK = 1023.0        # pc_error --resolution for 10-bit content (the anchors' setting)
COLOUR_PEAK = 255.0
_FIRST_K = 8                 # neighbours fetched at once to find ties at the nearest distance
_MAX_K = 64                  # ties beyond this many equidistant points are ignored


@dataclass
class Direction:
    """Errors of one direction X→Y, averaged over the points of X (after merging duplicates)."""

    points: int
    d1_mse: float
    d2_mse: float | None
    y_mse: float | None
    u_mse: float | None
    v_mse: float | None
    d1_max: float            # largest squared nearest-neighbour distance (Hausdorff squared)
    d2_max: float | None     # largest point-to-plane squared error


@dataclass
class Metrics:
    """Both directions and the symmetric final values. PSNR of a zero error is +inf."""

    a_to_b: Direction
    b_to_a: Direction
    peak: float
    points_a: int
    points_b: int
    duplicates_a: int
    duplicates_b: int
    normals: str             # "given", "estimated (PCA, 12 nearest)" or "none"

    @property
    def d1_mse(self) -> float:
        return max(self.a_to_b.d1_mse, self.b_to_a.d1_mse)

    @property
    def d2_mse(self) -> float | None:
        return _worse(self.a_to_b.d2_mse, self.b_to_a.d2_mse)

    @property
    def d1_psnr(self) -> float:
        return geometry_psnr(self.d1_mse, self.peak)

    @property
    def d2_psnr(self) -> float | None:
        return None if self.d2_mse is None else geometry_psnr(self.d2_mse, self.peak)

    def colour_mse(self, channel: str) -> float | None:
        return _worse(getattr(self.a_to_b, f"{channel}_mse"), getattr(self.b_to_a, f"{channel}_mse"))

    def colour_psnr(self, channel: str) -> float | None:
        mse = self.colour_mse(channel)
        return None if mse is None else psnr(mse, COLOUR_PEAK)

    @property
    def hausdorff(self) -> float:
        """Symmetric Hausdorff distance (Euclidean, input units)."""
        return math.sqrt(max(self.a_to_b.d1_max, self.b_to_a.d1_max))

    def as_dict(self) -> dict:
        """Flat dict: symmetric values at top level, each direction under `a_to_b` / `b_to_a`."""
        out = {
            "d1_mse": self.d1_mse, "d1_psnr": self.d1_psnr,
            "d2_mse": self.d2_mse, "d2_psnr": self.d2_psnr,
        }
        for ch in "yuv":
            out[f"{ch}_mse"] = self.colour_mse(ch)
            out[f"{ch}_psnr"] = self.colour_psnr(ch)
        hd_sq = self.hausdorff ** 2
        out.update(hausdorff=self.hausdorff, hausdorff_psnr=geometry_psnr(hd_sq, self.peak),
                   peak=self.peak, points_a=self.points_a, points_b=self.points_b,
                   duplicates_a=self.duplicates_a, duplicates_b=self.duplicates_b,
                   normals=self.normals)
        for name, d in (("a_to_b", self.a_to_b), ("b_to_a", self.b_to_a)):
            sub = asdict(d)
            sub["d1_psnr"] = geometry_psnr(d.d1_mse, self.peak)
            sub["d2_psnr"] = None if d.d2_mse is None else geometry_psnr(d.d2_mse, self.peak)
            for ch in "yuv":
                mse = sub[f"{ch}_mse"]
                sub[f"{ch}_psnr"] = None if mse is None else psnr(mse, COLOUR_PEAK)
            out[name] = sub
        return out


def psnr(mse: float, peak: float) -> float:
    """10·log10(peak² / mse); +inf for a zero error."""
    return math.inf if mse <= 0 else 10.0 * math.log10(peak * peak / mse)


def geometry_psnr(mse: float, peak: float = DEFAULT_PEAK) -> float:
    """pc_error's geometry PSNR, 10·log10(3·peak² / mse): the 3 counts the three coordinates."""
    return math.inf if mse <= 0 else 10.0 * math.log10(3.0 * peak * peak / mse)


def _worse(x: float | None, y: float | None) -> float | None:
    return None if x is None or y is None else max(x, y)


def _check_cloud(name: str, positions, colours, normals) -> None:
    pos = np.asarray(positions)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] == 0:
        raise InputError(f"{name}: positions must be a non-empty N×3 array, got shape {pos.shape}")
    if not np.issubdtype(pos.dtype, np.number) or not np.all(np.isfinite(pos)):
        raise InputError(f"{name}: positions must be finite numbers")
    for what, arr in (("colours", colours), ("normals", normals)):
        if arr is None:
            continue
        a = np.asarray(arr)
        if a.shape != pos.shape:
            raise InputError(f"{name}: {what} must be {pos.shape[0]}×3 like the positions, "
                             f"got shape {a.shape}")
        if not np.issubdtype(a.dtype, np.number) or not np.all(np.isfinite(a)):
            raise InputError(f"{name}: {what} must be finite numbers")
    if colours is not None:
        c = np.asarray(colours)
        if c.min() < 0 or c.max() > 255:
            raise InputError(f"{name}: colours must be 8-bit values 0..255")


def _unit(normals: np.ndarray, name: str) -> np.ndarray:
    length = np.linalg.norm(normals, axis=1)
    if np.any(length == 0):
        raise InputError(f"{name}: {int((length == 0).sum())} normals have zero length")
    return normals / length[:, None]


class _Neighbours:
    """Nearest neighbours of every point of X in Y, with the ties at the nearest distance."""

    def __init__(self, x: np.ndarray, y: np.ndarray, tree_y: cKDTree, k: int, workers: int):
        self.x, self.y, self.tree, self.workers = x, y, tree_y, workers
        self.k = min(k, y.shape[0])
        self.idx, self.sq = self._query(np.arange(x.shape[0]), self.k)
        self.first = self.idx[:, 0]
        self.min_sq = self.sq[:, 0]

    def _query(self, rows: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        _, idx = self.tree.query(self.x[rows], k=k, workers=self.workers)
        idx = idx.reshape(rows.size, k)
        # Squared distances recomputed from the coordinates: exact for grid data, so ties are
        # found by equality and a shift of d gives exactly d².
        diff = self.x[rows, None, :] - self.y[idx]
        sq = np.einsum("nkc,nkc->nk", diff, diff)
        order = np.argsort(sq, axis=1, kind="stable")
        return np.take_along_axis(idx, order, 1), np.take_along_axis(sq, order, 1)

    def tie_groups(self):
        """Yield (rows, idx, mask): neighbour indices and which of them tie for the nearest."""
        rows = np.arange(self.x.shape[0])
        idx, sq, k = self.idx, self.sq, self.k
        while True:
            mask = sq == sq[:, :1]
            full = mask[:, -1] if k < min(_MAX_K, self.y.shape[0]) else np.zeros(rows.size, bool)
            keep = ~full
            yield rows[keep], idx[keep], mask[keep]
            if not full.any():
                return
            rows = rows[full]
            k = min(2 * k, _MAX_K, self.y.shape[0])
            idx, sq = self._query(rows, k)


def _direction(nb: _Neighbours, normals_y: np.ndarray | None, yuv_x: np.ndarray | None,
               yuv_y: np.ndarray | None) -> Direction:
    n = nb.x.shape[0]
    d1 = nb.min_sq
    d2 = np.empty(n) if normals_y is not None else None
    err = np.empty((n, 3)) if yuv_x is not None else None
    if d2 is not None or err is not None:
        for rows, idx, mask in nb.tie_groups():
            count = mask.sum(1)
            if d2 is not None:
                # neighborsProc=1: the squared projections of equidistant neighbours are averaged.
                diff = nb.x[rows, None, :] - nb.y[idx]
                proj = np.einsum("nkc,nkc->nk", diff, normals_y[idx])
                d2[rows] = np.where(mask, proj * proj, 0.0).sum(1) / count
            if err is not None:
                # ... and so are the colours of equidistant neighbours, before the difference.
                mean = (yuv_y[idx] * mask[..., None]).sum(1) / count[:, None]
                err[rows] = yuv_x[rows] - mean
    colour = None if err is None else (err * err).mean(axis=0)
    return Direction(
        points=n, d1_mse=float(d1.mean()),
        d2_mse=None if d2 is None else float(d2.mean()),
        y_mse=None if colour is None else float(colour[0]),
        u_mse=None if colour is None else float(colour[1]),
        v_mse=None if colour is None else float(colour[2]),
        d1_max=float(d1.max()), d2_max=None if d2 is None else float(d2.max()))


def compute_metrics(positions_a: np.ndarray, positions_b: np.ndarray, *,
                    colours_a: np.ndarray | None = None, colours_b: np.ndarray | None = None,
                    normals_a: np.ndarray | None = None, peak: float = DEFAULT_PEAK,
                    point_to_plane: bool = True, colour: bool | None = None,
                    workers: int = -1) -> Metrics:
    """D1, D2, colour and Hausdorff between reference A and test cloud B, as pc_error does.

    `normals_a` are the reference's normals (estimated by PCA over 12 neighbours when None and
    `point_to_plane` is set). Colour metrics are computed when both clouds have colours (or when
    `colour=True`, which then requires them). Duplicate positions are merged first (dropdups=2).
    """
    _check_cloud("cloud A", positions_a, colours_a, normals_a)
    _check_cloud("cloud B", positions_b, colours_b, None)
    if not math.isfinite(peak) or peak <= 0:
        raise InputError(f"peak must be a positive number, got {peak}")
    have_colour = colours_a is not None and colours_b is not None
    if colour and not have_colour:
        raise InputError("colour metrics need colours on both clouds")
    use_colour = have_colour if colour is None else bool(colour)

    a = merge_duplicates(positions_a, colours_a if use_colour else None, normals_a)
    b = merge_duplicates(positions_b, colours_b if use_colour else None)
    tree_a, tree_b = cKDTree(a.positions), cKDTree(b.positions)
    k = _FIRST_K if (point_to_plane or use_colour) else 1
    ab = _Neighbours(a.positions, b.positions, tree_b, k, workers)
    ba = _Neighbours(b.positions, a.positions, tree_a, k, workers)

    normals_b = None
    label = "none"
    if point_to_plane:
        if a.normals is not None:
            na, label = _unit(a.normals, "cloud A"), "given"
        else:
            na = estimate_normals(a.positions, tree=tree_a, workers=workers)
            label = f"estimated (PCA, {NORMAL_NEIGHBOURS} nearest)"
        normals_b = transfer_normals(na, ab.first, ba.first)
    else:
        na = None

    yuv_a = rgb_to_yuv_bt709(a.colours) if use_colour else None
    yuv_b = rgb_to_yuv_bt709(b.colours) if use_colour else None
    return Metrics(
        a_to_b=_direction(ab, normals_b, yuv_a, yuv_b),
        b_to_a=_direction(ba, na, yuv_b, yuv_a),
        peak=float(peak), points_a=a.positions.shape[0], points_b=b.positions.shape[0],
        duplicates_a=a.duplicates, duplicates_b=b.duplicates, normals=label)

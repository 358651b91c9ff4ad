"""Point-cloud distortion the way MPEG's pc_error computes it (D1, D2, colour PSNR, Hausdorff).

A is the reference (the original), B the cloud under test (the decoded one). Each direction X→Y
takes every point of X, finds its nearest point in Y and averages an error over the points of X;
the symmetric ("final") value is the worse direction. docs/metrics.md has the definitions.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from .colour import rgb_to_ycbcr_bt709
from .duplicates import merge_duplicates
from .normals import NORMAL_NEIGHBOURS, estimate_normals, transfer_normals

DEFAULT_PEAK = 1023.0        # pc_error --resolution for 10-bit content (the anchors' setting)
COLOUR_PEAK = 255.0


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
        """Symmetric MSE of channel "y", "u" or "v": the worse direction, channel by channel."""
        key = f"{channel}_mse"
        return _worse(getattr(self.a_to_b, key), getattr(self.b_to_a, key))

    def colour_psnr(self, channel: str) -> float | None:
        mse = self.colour_mse(channel)
        return None if mse is None else psnr(mse, COLOUR_PEAK)

    @property
    def hausdorff(self) -> float:
        """Symmetric Hausdorff distance (Euclidean, input units)."""
        return math.sqrt(max(self.a_to_b.d1_max, self.b_to_a.d1_max))

    def as_dict(self) -> dict:
        """Symmetric values at the top level, each direction under `a_to_b` / `b_to_a`."""
        out = {"d1_mse": self.d1_mse, "d1_psnr": self.d1_psnr,
               "d2_mse": self.d2_mse, "d2_psnr": self.d2_psnr}
        for ch in "yuv":
            out[f"{ch}_mse"] = self.colour_mse(ch)
            out[f"{ch}_psnr"] = self.colour_psnr(ch)
        out.update(hausdorff=self.hausdorff,
                   hausdorff_psnr=geometry_psnr(self.hausdorff ** 2, self.peak),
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
    """pc_error's geometry PSNR, 10·log10(3·peak² / mse)."""
    return math.inf if mse <= 0 else 10.0 * math.log10(3.0 * peak * peak / mse)


def _worse(x: float | None, y: float | None) -> float | None:
    return None if x is None or y is None else max(x, y)


def _check_cloud(name: str, positions, colours, normals) -> None:
    pos = np.asarray(positions)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] == 0:
        raise InputError(f"{name}: positions must be a non-empty N×3 array, got shape {pos.shape}")
    for what, arr in (("positions", positions), ("colours", colours), ("normals", normals)):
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
            raise InputError(f"{name}: colours must be 8-bit values 0..255, "
                             f"found {c.min()}..{c.max()}")


def _unit(normals: np.ndarray, name: str) -> np.ndarray:
    length = np.linalg.norm(normals, axis=1)
    if np.any(length == 0):
        raise InputError(f"{name}: {int((length == 0).sum())} normals have zero length")
    return normals / length[:, None]


def _nearest(x: np.ndarray, tree_y: cKDTree, workers: int) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest point of Y for every point of X, and the error vectors x − y."""
    _, idx = tree_y.query(x, k=1, workers=workers)
    return idx, x - tree_y.data[idx]


def _direction(x_idx: np.ndarray, err: np.ndarray, normals_y: np.ndarray | None,
               ycc_x: np.ndarray | None, ycc_y: np.ndarray | None) -> Direction:
    # Squared distances from the coordinates, not the tree's rounded Euclidean distance:
    # exact for grid data, so a shift by d gives exactly d².
    d1 = np.einsum("nc,nc->n", err, err)
    d2 = None
    if normals_y is not None:
        proj = np.einsum("nc,nc->n", err, normals_y[x_idx])
        d2 = proj * proj
    colour = None
    if ycc_x is not None:
        diff = ycc_x - ycc_y[x_idx]
        colour = np.einsum("nc,nc->c", diff, diff) / diff.shape[0]
    return Direction(
        points=int(err.shape[0]), d1_mse=float(d1.mean()),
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
    `point_to_plane` is set). Colour metrics are computed when both clouds have colours and
    `colour` is None, always when True (both must then have colours), never when False.
    Duplicate positions are merged first, averaging their colours (pc_error's dropdups=2).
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
    in_b, err_ab = _nearest(a.positions, tree_b, workers)
    in_a, err_ba = _nearest(b.positions, tree_a, workers)

    normals_b = normals_used = None
    label = "none"
    if point_to_plane:
        if a.normals is not None:
            normals_used, label = _unit(a.normals, "cloud A normals"), "given"
        else:
            normals_used = estimate_normals(a.positions, tree=tree_a, workers=workers)
            label = f"estimated (PCA, {NORMAL_NEIGHBOURS} nearest)"
        normals_b = transfer_normals(normals_used, in_b, in_a)

    ycc_a = rgb_to_ycbcr_bt709(a.colours) if use_colour else None
    ycc_b = rgb_to_ycbcr_bt709(b.colours) if use_colour else None
    return Metrics(
        a_to_b=_direction(in_b, err_ab, normals_b, ycc_a, ycc_b),
        b_to_a=_direction(in_a, err_ba, normals_used, ycc_b, ycc_a),
        peak=float(peak), points_a=a.positions.shape[0], points_b=b.positions.shape[0],
        duplicates_a=a.duplicates, duplicates_b=b.duplicates, normals=label)

"""Point-cloud distortion exactly as MPEG's pc_error computes it (D1, D2, colour, Hausdorff).

A is the reference (the original), B the cloud under test (the decoded one). Each direction X→Y
takes every point of X, finds its equidistant nearest neighbours in Y (neighbours.py) and
averages an error over the points of X; the symmetric ("final") value is the worse direction.
The defaults are pc_error's: `--dropdups=2 --neighborsProc=1 --averageNormals=1 --mseSpace=1`.
docs/metrics.md has the definitions and the check against pc_error itself.
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from .colour import rgb_to_yuv_pc_error
from .duplicates import DROPDUPS_MODES, Prepared, prepare_cloud
from .neighbours import Neighbours, equidistant_neighbours, squared_distances
from .normals import NORMAL_NEIGHBOURS, estimate_normals, transfer_normals

DEFAULT_PEAK = 1023.0        # pc_error --resolution for 10-bit content (the anchors' setting)
COLOUR_PEAK = 255.0
NEIGHBORS_PROC_MODES = (1, 2)   # pc_error's 1 (average) and 2 (average weighted by duplicates)
_UNIT_TOLERANCE = 1e-3
_ROWS = 1 << 17


@dataclass
class Direction:
    """Errors of one direction X→Y, averaged over the points of X (as pc_error keeps them)."""

    points: int
    d1_mse: float
    d2_mse: float | None
    y_mse: float | None      # colour MSEs on the 0..255 scale: pc_error's value (0..1) × 255²
    u_mse: float | None
    v_mse: float | None
    d1_max: float            # largest squared nearest distance: pc_error's Hausdorff (p2point)
    d2_max: float | None     # largest point-to-plane error: pc_error's Hausdorff (p2plane)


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
    dropdups: int = 2
    neighbors_proc: int = 1
    warnings: list[str] = field(default_factory=list)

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
        """pc_error's symmetric Hausdorff (p2point): the largest *squared* nearest distance."""
        return max(self.a_to_b.d1_max, self.b_to_a.d1_max)

    @property
    def hausdorff_distance(self) -> float:
        """The Hausdorff distance itself (input units): the square root of `hausdorff`."""
        return math.sqrt(self.hausdorff)

    @property
    def hausdorff_d2(self) -> float | None:
        """pc_error's symmetric Hausdorff (p2plane): the largest point-to-plane error."""
        return _worse(self.a_to_b.d2_max, self.b_to_a.d2_max)

    def as_dict(self) -> dict:
        """Symmetric values at the top level, each direction under `a_to_b` / `b_to_a`."""
        out = {"d1_mse": self.d1_mse, "d1_psnr": self.d1_psnr,
               "d2_mse": self.d2_mse, "d2_psnr": self.d2_psnr}
        for ch in "yuv":
            out[f"{ch}_mse"] = self.colour_mse(ch)
            out[f"{ch}_psnr"] = self.colour_psnr(ch)
        h2 = self.hausdorff_d2
        out.update(hausdorff=self.hausdorff,
                   hausdorff_psnr=geometry_psnr(self.hausdorff, self.peak),
                   hausdorff_distance=self.hausdorff_distance,
                   hausdorff_d2=h2,
                   hausdorff_d2_psnr=None if h2 is None else geometry_psnr(h2, self.peak),
                   peak=self.peak, points_a=self.points_a, points_b=self.points_b,
                   duplicates_a=self.duplicates_a, duplicates_b=self.duplicates_b,
                   normals=self.normals, dropdups=self.dropdups,
                   neighbors_proc=self.neighbors_proc, warnings=list(self.warnings))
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
    if np.abs(pos).max() >= np.finfo(np.float32).max:
        raise InputError(f"{name}: positions do not fit float32 (pc_error reads them as float)")
    if colours is not None:
        c = np.asarray(colours)
        if c.min() < 0 or c.max() > 255 or not np.array_equal(c, np.round(c)):
            raise InputError(f"{name}: colours must be 8-bit integers 0..255, "
                             f"found {c.min()}..{c.max()}")


def auto_peak(positions: np.ndarray, tree: cKDTree, workers: int = -1) -> float:
    """pc_error's peak without --resolution: the largest distance from a point to its nearest
    other point (points with a duplicate, at distance ≤ 1e-5, are left out)."""
    if positions.shape[0] < 2:
        raise InputError("the peak cannot be derived from a cloud of one point; give one")
    _, idx = tree.query(positions, k=2, workers=workers)
    d = squared_distances(positions[:, None, :], positions[idx]).max(axis=1)
    d = d[d > 1e-10]
    if d.shape[0] == 0:
        raise InputError("the peak cannot be derived: every point has a duplicate; give one")
    return math.sqrt(float(d.max()))


def _direction(x: Prepared, y: Prepared, nb: Neighbours, normals_y: np.ndarray | None,
               colour: bool) -> Direction:
    n = x.positions.shape[0]
    x32, y32 = x.positions.astype(np.float32), y.positions.astype(np.float32)
    yuv_x = rgb_to_yuv_pc_error(x.colours) if colour else None
    d2_sum = d2_max = 0.0
    sse = np.zeros(3)
    for s in range(0, n, _ROWS):       # row chunks bound the per-neighbour temporaries
        e = min(n, s + _ROWS)
        lo, hi = nb.ptr[s], nb.ptr[e]
        counts = nb.counts[s:e]
        starts = nb.ptr[s:e] - lo
        rows = np.repeat(np.arange(s, e), counts)
        idx = nb.idx[lo:hi]
        if normals_y is not None:
            # Each equidistant neighbour's own error along its own normal, in float32 like
            # pc_error (pow(float, 2.f)), then the mean over the neighbours in float64.
            diff = x32[rows] - y32[idx]
            nrm = normals_y[idx]
            dot = diff[:, 0] * nrm[:, 0] + diff[:, 1] * nrm[:, 1] + diff[:, 2] * nrm[:, 2]
            per_point = np.add.reduceat((dot * dot).astype(np.float64), starts) / counts
            d2_sum += float(per_point.sum())
            d2_max = max(d2_max, float(per_point.max()))
        if colour:
            w = y.weights[idx]
            total = np.add.reduceat(y.colours[idx] * w[:, None], starts, axis=0)
            weight = np.add.reduceat(w, starts)
            mean = np.floor(total / weight[:, None] + 0.5)      # C round(): half away from 0
            diff_c = yuv_x[s:e] - rgb_to_yuv_pc_error(mean)
            sse += np.sum((diff_c * diff_c).astype(np.float64), axis=0)
    has_d2 = normals_y is not None
    mse = [float(v) / n * COLOUR_PEAK * COLOUR_PEAK if colour else None for v in sse]
    return Direction(points=n, d1_mse=float(nb.d2.sum() / n),
                     d2_mse=d2_sum / n if has_d2 else None,
                     y_mse=mse[0], u_mse=mse[1], v_mse=mse[2],
                     d1_max=float(nb.d2.max()), d2_max=d2_max if has_d2 else None)


def compute_metrics(positions_a: np.ndarray, positions_b: np.ndarray, *,
                    colours_a: np.ndarray | None = None, colours_b: np.ndarray | None = None,
                    normals_a: np.ndarray | None = None, peak: float | None = DEFAULT_PEAK,
                    point_to_plane: bool = True, colour: bool | None = None,
                    dropdups: int = 2, neighbors_proc: int = 1,
                    workers: int = -1) -> Metrics:
    """D1, D2, colour and Hausdorff between reference A and test cloud B, as pc_error does.

    `normals_a` are the reference's normals, used as given (pc_error does not rescale them);
    when None and `point_to_plane` is set they are estimated by PCA over 12 neighbours. Colour
    metrics are computed when both clouds have colours and `colour` is None, always when True
    (both must then have colours), never when False. `peak` None is pc_error's peak without
    `--resolution` (the largest nearest-neighbour distance in A). `dropdups` and
    `neighbors_proc` are pc_error's `--dropdups` (0, 1, 2) and `--neighborsProc` (1, 2).
    """
    _check_cloud("cloud A", positions_a, colours_a, normals_a)
    _check_cloud("cloud B", positions_b, colours_b, None)
    if peak is not None and (not math.isfinite(peak) or peak <= 0):
        raise InputError(f"peak must be a positive number, got {peak}")
    if dropdups not in DROPDUPS_MODES:
        raise InputError(f"dropdups must be one of {DROPDUPS_MODES}, got {dropdups}")
    if neighbors_proc not in NEIGHBORS_PROC_MODES:
        raise InputError(f"neighbors_proc must be one of {NEIGHBORS_PROC_MODES}, "
                         f"got {neighbors_proc}")
    have_colour = colours_a is not None and colours_b is not None
    if colour and not have_colour:
        raise InputError("colour metrics need colours on both clouds")
    use_colour = have_colour if colour is None else bool(colour)
    warnings: list[str] = []

    label = "none"
    estimating = point_to_plane and normals_a is None
    if point_to_plane and not estimating:
        label = "given"
        length = np.linalg.norm(np.asarray(normals_a, dtype=np.float64), axis=1)
        off = int((np.abs(length - 1.0) > _UNIT_TOLERANCE).sum())
        if off:
            warnings.append(f"{off} normals of A are not unit length; used as given, as "
                            "pc_error does (D2 scales with their squared length)")
    # Normals are estimated in a second thread while the neighbour searches run: both release
    # the GIL for most of their time.
    with ThreadPoolExecutor(max_workers=1) as pool:
        estimated = pool.submit(estimate_normals, positions_a, workers=workers) \
            if estimating else None
        a = prepare_cloud(positions_a, colours_a if use_colour else None,
                          normals_a if point_to_plane and not estimating else None, dropdups,
                          neighbors_proc)
        b = prepare_cloud(positions_b, colours_b if use_colour else None, None, dropdups,
                          neighbors_proc)
        used_peak = auto_peak(a.positions, cKDTree(a.positions), workers) if peak is None \
            else float(np.float32(peak))
        ab = equidistant_neighbours(a.positions, b.positions)
        ba = equidistant_neighbours(b.positions, a.positions)
        if estimated is not None:
            a.normals = estimated.result()[a.source].astype(np.float32)
            label = f"estimated (PCA, {NORMAL_NEIGHBOURS} nearest)"
    unmatched = ab.unmatched + ba.unmatched
    if unmatched:
        warnings.append(f"{unmatched} points have more tied neighbours than pc_error keeps and "
                        "pc_error's own search would not find them all (coordinates too far "
                        "apart for its float bounds); the lowest-index ones were used")
    normals_b = None if a.normals is None else transfer_normals(a.normals, ab, ba)
    return Metrics(
        a_to_b=_direction(a, b, ab, normals_b, use_colour),
        b_to_a=_direction(b, a, ba, a.normals, use_colour),
        peak=used_peak, points_a=a.positions.shape[0], points_b=b.positions.shape[0],
        duplicates_a=a.duplicates, duplicates_b=b.duplicates, normals=label,
        dropdups=dropdups, neighbors_proc=neighbors_proc, warnings=warnings)

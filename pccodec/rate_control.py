"""Rate and quality targets: the encoder picks the voxel size once, then tolerance and colour qp
frame by frame, from simple models refined by what it has coded (docs/encoder-presets.md).

One probe on the first frame (a few intra codings of it) and one coding pass: no frame is
coded twice. Two knobs, each driven by one target:

- geometry: the voxel size (per stream: the grid is in the sequence header) and the tolerance
  of predicted frames, by `target_d1` or, in a stream whose colour cannot move, by the bitrate;
- colour: the qp of every frame, by `target_y` or by the bitrate.

Each knob keeps a running total (bytes or squared error) and asks of the next frame what the
frames left must average to land on the target; its model (bytes or error against the knob,
shaped by the loot sweep of docs/results.md) is scaled by what the last frames gave.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

# The voxel sizes a geometry target chooses from (TMC13's positionQuantizationScale 1 … 1/8),
# the tolerances frames choose from (each adds the voxels at one more squared distance) and the
# largest a grid uses before a coarser grid is cheaper (the loot sweep's envelope).
VOXEL_LADDER = (1.0, 4 / 3, 1.6, 2.0, 8 / 3, 4.0, 8.0)
TOLERANCES = (0.0,) + tuple(math.sqrt(k) for k in range(1, 65))
MAX_TOLERANCE_FINE, MAX_TOLERANCE_COARSE = 4.0, 2.5

# Priors, loot 1–10 (docs/results.md, lossy geometry sweep): a predicted frame's geometry bytes
# over the key frame's, and its D1 squared error (voxel² at voxel size 1; at coarser grids a
# factor on the key frame's quantisation error), against the tolerance.
_RATIO_FINE = ((0, 0.906), (1, 0.471), (1.5, 0.349), (2, 0.296), (2.5, 0.229), (3, 0.196),
               (4, 0.165), (8, 0.08))
_RATIO_COARSE = ((0, 0.85), (1, 0.38), (1.8, 0.24), (2.5, 0.15), (8, 0.04))
_MSE_FINE = ((0, 0.0), (1, 0.284), (1.5, 0.350), (2, 0.4165), (2.5, 0.498), (3, 0.563),
             (4, 0.654), (8, 1.3))
_MSE_COARSE_FACTOR = ((0, 1.0), (1, 1.5), (1.8, 1.74), (2.5, 2.1), (8, 4.0))
# A predicted frame's cost at a fixed tolerance against its distance d from its key frame
# (_Growth): the priors' bytes (and D1 error) × exp(a + c·[d = 1] + b·(ln d − GROWTH_MID)),
# GROWTH_MID the mean ln d of the 10-frame GOP the priors above come from. The (c, b) priors
# were measured on loot 1–15 at tolerances 2 and 3 (the frame after the key frame costs e^−1.1
# of the others' bytes and e^−0.35 of their error; no steady growth further on), each worth
# GROWTH_WEIGHT frames (docs/encoder-presets.md, "How it decides").
GROWTH_MID = math.log(math.factorial(9)) / 9
GROWTH_BYTES, GROWTH_MSE = (-1.1, 0.0), (-0.35, 0.0)     # (c, b) priors of _Growth
GROWTH_WEIGHT = 4.0
# The scale a is pulled towards the priors by this many frames' worth, so that the first
# predicted frames do not set the level alone (best of 0, 1, 3 on the loot 1–15 replay).
SCALE_WEIGHT = 3.0
LEVEL_BAND = 0.02          # the level moves only when the landing it predicts is this far off
QP_RANGE = (1, 63)
PROBE_QPS = (16, 34)
LANDING = 0.05            # the bitrate target is met within ±5 %
SMOOTHING = 0.5           # weight of the newest frame in each model's scale
SCALE_LIMIT = 3.0         # a model's scale stays within 1/3..3 of the prior
# A frame moves its qp by at most QP_STEP, so a cheap frame does not swing the next one to the
# other extreme.
QP_STEP = 4


def _interp(table, x: float, log: bool = True) -> float:
    xs = [a for a, _ in table]
    ys = [b for _, b in table]
    if log:
        return float(np.exp(np.interp(x, xs, np.log(np.maximum(ys, 1e-9)))))
    return float(np.interp(x, xs, ys))


@dataclass
class Targets:
    bitrate: float | None = None         # Mbit/s at the stream's frame rate
    d1: float | None = None              # geometry PSNR, dB (peak `peak`, docs/metrics.md)
    y: float | None = None               # luma PSNR, dB (on the coded voxels)
    peak: float = 1023.0

    def any(self) -> bool:
        return any(v is not None for v in (self.bitrate, self.d1, self.y))

    def as_dict(self) -> dict:
        return {k: v for k, v in (("bitrate_mbit_per_s", self.bitrate), ("d1_db", self.d1),
                                  ("y_db", self.y)) if v is not None}


def _mse_for_psnr(db: float, peak: float, geometry: bool) -> float:
    return (3.0 if geometry else 1.0) * peak * peak / 10 ** (db / 10)


def _psnr(mse: float, peak: float, geometry: bool) -> float:
    return math.inf if mse <= 0 else 10 * math.log10((3.0 if geometry else 1.0) * peak * peak
                                                      / mse)


@dataclass
class _Scale:
    """A model's correction: the geometric mean, smoothed, of observed over predicted."""

    log: float = 0.0
    seen: int = 0

    def update(self, observed: float, predicted: float) -> None:
        if observed <= 0 or predicted <= 0:
            return
        r = min(max(math.log(observed / predicted), -math.log(SCALE_LIMIT)),
                math.log(SCALE_LIMIT))
        self.log = r if self.seen == 0 else (1 - SMOOTHING) * self.log + SMOOTHING * r
        self.seen += 1

    @property
    def factor(self) -> float:
        return math.exp(self.log)


class _Growth:
    """log(observed / prior) of the predicted frames coded = a + c·[d = 1] + b·(ln d − MID),
    d a frame's distance from its key frame: least squares, with c and b pulled towards their
    priors by GROWTH_WEIGHT frames' worth of evidence (a by SCALE_WEIGHT towards 0). a is the
    scale of the whole sequence (every frame counts the same: one frame's luck does not swing
    the next frame's choice),
    c says the frame after a key frame is cheaper, b how the cost grows further on."""

    def __init__(self, c0: float, b0: float) -> None:
        self.prior = np.array([0.0, c0, b0])
        self.coef = self.prior.copy()
        self.rows: list[np.ndarray] = []
        self.ys: list[float] = []

    @staticmethod
    def features(d: int) -> np.ndarray:
        return np.array([1.0, float(d == 1), math.log(max(d, 1)) - GROWTH_MID])

    def update(self, d: int, observed: float, predicted: float) -> None:
        if observed <= 0 or predicted <= 0:
            return
        self.rows.append(self.features(d))
        self.ys.append(min(max(math.log(observed / predicted), -math.log(SCALE_LIMIT)),
                           math.log(SCALE_LIMIT)))
        x, y = np.array(self.rows), np.array(self.ys)
        w = np.diag([SCALE_WEIGHT, GROWTH_WEIGHT, GROWTH_WEIGHT])
        self.coef = np.linalg.solve(x.T @ x + w, x.T @ y + w @ self.prior)

    def factor(self, d: int) -> float:
        return math.exp(float(self.features(d) @ self.coef))


def _bracket(values: list[float], want: float) -> tuple[int, int, float]:
    """Where `want` falls on `values` (one a tolerance of TOLERANCES, monotone): the two
    neighbouring tolerances and the share of frames the first must take, in the quantity's
    own (linear) units, so that the frames average `want`."""
    sign = 1.0 if values[-1] >= values[0] else -1.0
    v = [sign * x for x in values]
    w = sign * want
    if w <= v[0]:
        return 0, 0, 1.0
    if w >= v[-1]:
        return len(v) - 1, len(v) - 1, 1.0
    i = next(j for j in range(1, len(v)) if v[j] >= w) - 1
    span = v[i + 1] - v[i]
    return i, i + 1, 1.0 if span <= 0 else (v[i + 1] - w) / span


@dataclass
class Plan:
    """What the probe decided before the first frame is coded."""

    voxel_size: float | None            # None: the grid the user or the default chose
    geometry: str | None                # "rate" | "d1" | None (tolerance stays as given)
    colour: str | None                  # "rate" | "y" | None (qp stays as given)
    qp: int                             # the first frame's colour qp (0: lossless)


class RateController:
    """Chooses each frame's tolerance and colour qp; `after()` tells it what a frame cost."""

    def __init__(self, targets: Targets, frame_count: int, fps: float, max_gop: int) -> None:
        self.t = targets
        self.n = frame_count
        self.fps = fps
        self.max_gop = max_gop
        self.budget = (None if targets.bitrate is None
                       else targets.bitrate * 1e6 / 8 / fps * frame_count)   # bytes
        self.plan: Plan | None = None
        self.k = 0
        self.bytes = 0
        self.colour_bytes = 0
        self.d1_sse = 0.0           # sum over frames of each frame's D1 squared error
        self.y_sse = 0.0
        self._key_bytes = 0.0       # geometry bytes of a key frame on the chosen grid (probe)
        self._key_mse = 0.0         # its D1 error (quantisation only)
        self._fine = True
        self._growth = _Growth(*GROWTH_BYTES)      # predicted geometry bytes against the prior
        self._mse_growth = _Growth(*GROWTH_MSE)    # predicted D1 error against the prior
        self._gop_key = 0           # index of the current GOP's key frame
        self._gop_key_bytes = 0.0   # its geometry bytes (the probe's until it is coded)
        self._dither = 0.0          # share of frames owed to the lower of two tolerances
        self._level: float | None = None   # what each predicted frame is to cost (model units)
        self._colour = {True: _Scale(), False: _Scale()}   # colour bytes, key / predicted
        self._ymse = {True: _Scale(), False: _Scale()}
        self._c16 = self._kappa = 0.0   # colour bytes at qp 16, qp per halving
        self._y16 = self._lam = 0.0     # luma error at qp 16, qp per doubling
        self.tolerance = 0.0
        self.qp = 0
        self._last_predicted = 0.0
        self.history: list[tuple[float, int]] = []
        self.file_bytes: int | None = None  # the stream's size, once written (finish())

    # --- the probe --------------------------------------------------------------------------
    def probe(self, frames: list[np.ndarray], colours: np.ndarray | None, *, intra_only: bool,
              voxel_size: float | None, bits: int | None, tolerance_given: bool,
              colour_mode: str | None, colour_qp_given: bool) -> Plan:
        """Decide the knobs from frame 0 (`frames`: every frame's input positions, for the
        grid's extent; `colours`: frame 0's, or None without colour)."""
        t = self.t
        has_colour = colours is not None
        colour_free = has_colour and colour_mode != "lossless" and not colour_qp_given
        geometry_free = not intra_only and not tolerance_given and self.n > 1
        if t.bitrate is not None and t.d1 is not None and t.y is not None:
            raise InputError("give at most two targets: a bitrate and one quality, or D1 and Y")
        if t.y is not None and not has_colour:
            raise InputError("--target-y needs colour in the input")
        if t.y is not None and not colour_free:
            raise InputError("--target-y chooses the colour qp: drop --colour lossless / "
                             "--colour-qp")
        if t.d1 is not None and not geometry_free:
            raise InputError("--target-d1 chooses the tolerance of predicted frames: it needs "
                             "predicted frames and no --tolerance"
                             + (" (drop --intra-only)" if intra_only else ""))
        geometry = "d1" if t.d1 is not None else None
        colour = "y" if t.y is not None else None
        if t.bitrate is not None:
            if colour is None and colour_free:
                colour = "rate"
            elif geometry is None and geometry_free:
                geometry = "rate"
            else:
                what = ("--intra-only with lossless colour leaves nothing to adjust" if intra_only
                        else "a fixed --tolerance and colour leave nothing to adjust")
                raise InputError(f"--target-bitrate: {what} (allow lossy colour or predicted "
                                 "frames)")
        if bits is not None and geometry is not None:
            raise InputError("a geometry target chooses the voxel size: drop --bits")
        from .voxelize import choose_grid, merge_duplicates
        plan = Plan(voxel_size, geometry, colour, 0)
        if geometry is not None:
            plan.voxel_size = self._choose_grid(frames, voxel_size, colours if colour is None
                                                else None)
        grid = choose_grid(frames, plan.voxel_size, bits)
        if geometry is None:
            self._fine = True
        vox0, col0 = merge_duplicates(grid.quantise(frames[0]), colours)
        if self._key_bytes == 0.0:
            self._key_bytes = self._key_geometry(vox0, grid.bits)
        self.plan = plan
        if colour is not None:
            self._probe_colour(vox0, col0, grid.bits)
            plan.qp = self._first_qp(colour)
        return plan

    def _choose_grid(self, frames, voxel_size, colours) -> float:
        """The finest voxel size on which the target is reachable with some tolerance."""
        from .voxelize import choose_grid, merge_duplicates
        base = choose_grid(frames, None, None).voxel_size   # the default grid's voxel
        ladder = [voxel_size] if voxel_size is not None else [base * f for f in VOXEL_LADDER]
        t, chosen = self.t, None
        for s in ladder:
            try:
                grid = choose_grid(frames, s, None)
            except InputError:
                continue
            vox, col = merge_duplicates(grid.quantise(frames[0]), colours)
            key = self._key_geometry(vox, grid.bits)
            fine = s <= base * (1 + 1e-9)
            tmax = MAX_TOLERANCE_FINE if fine else MAX_TOLERANCE_COARSE
            if t.d1 is not None:
                want = _mse_for_psnr(t.d1, t.peak, True)
                mse_q = _quantisation_mse(frames[0], grid, vox)
                if mse_q > want:             # too coarse already: keep the finer grid
                    break
                chosen = (s, key, mse_q, fine)
                if self._seq_mse(self._frame_mse(tmax, fine, mse_q, s), mse_q) >= want:
                    break
                continue
            colour_bytes = 0.0
            if colours is not None:      # colour stays lossless on any grid: count it
                from .attributes.colour_encoder import encode_colours
                colour_bytes = 0.95 * len(encode_colours(vox, col, grid.bits))
            per_frame = self.budget / self.n
            if s == ladder[0]:
                lossless = self._seq_bytes(key, 0.0, fine) + colour_bytes
                if lossless < per_frame * (1 - LANDING):
                    raise InputError(
                        f"unreachable target: --target-bitrate {t.bitrate:g} is above what "
                        f"lossless geometry costs (about {self._mbit(lossless):.2f} Mbit/s)")
            chosen = (s, key, 0.0, fine)
            if self._seq_bytes(key, tmax, fine) + colour_bytes <= per_frame:
                break
        else:
            raise InputError(
                f"unreachable target: even voxel size {ladder[-1]:.4g} with tolerance "
                f"{MAX_TOLERANCE_COARSE:g} "
                + (f"needs more than {t.bitrate:g} Mbit/s" if t.d1 is None else
                   f"keeps D1 above {t.d1:g} dB"))
        if chosen is None:
            raise InputError(f"unreachable target: --target-d1 {t.d1:g} dB needs a finer grid "
                             f"than voxel size {ladder[0]:.4g}")
        s, self._key_bytes, self._key_mse, self._fine = chosen
        return s

    @staticmethod
    def _key_geometry(vox, bits) -> float:
        from .geometry.octree_encoder import encode_geometry
        return float(len(encode_geometry(vox, bits)[0]))

    def _probe_colour(self, vox, col, bits) -> None:
        from .attributes.colour_decoder import decode_colours
        from .attributes.colour_encoder import encode_colours
        sizes, errs = [], []
        for qp in PROBE_QPS:
            payload = encode_colours(vox, col, bits, qp=qp)
            sizes.append(len(payload))
            if self.t.y is not None:
                errs.append(_y_mse(col, decode_colours(vox, payload, bits)))
        dq = PROBE_QPS[1] - PROBE_QPS[0]
        self._c16 = float(sizes[0])
        self._kappa = dq / max(math.log2(sizes[0] / max(sizes[1], 1)), 0.05)
        if errs:
            self._y16 = max(errs[0], 1e-6)
            self._lam = dq / max(math.log2(max(errs[1], 1e-6) / self._y16), 0.05)
            best = _psnr(self._y_raw(QP_RANGE[0]), 255.0, False)
            if best < self.t.y - 0.3:
                raise InputError(f"unreachable target: --target-y {self.t.y:g} dB is above "
                                 f"what qp {QP_RANGE[0]} gives (about {best:.1f} dB); use "
                                 "--colour lossless")

    def _first_qp(self, colour: str) -> int:
        if colour == "y":
            return self._qp_for_error(_mse_for_psnr(self.t.y, 255.0, False), True)
        qp = self._qp_for_rest()
        if self._rest_colour(QP_RANGE[1]) * 0.8 > self._colour_budget():
            raise InputError(
                f"unreachable target: --target-bitrate {self.t.bitrate:g} leaves about "
                f"{self._mbit(max(self._colour_budget(), 0) / self.n):.2f} Mbit/s for colour "
                f"beside the geometry, below what qp {QP_RANGE[1]} needs (about "
                f"{self._mbit(self._rest_colour(QP_RANGE[1]) / self.n):.2f}); add --tolerance "
                "or a larger --voxel-size")
        return qp

    # --- models (raw: the prior; the scales say how far what was coded is from it) -----------
    def _seq_bytes(self, key: float, tol: float, fine: bool) -> float:
        """Mean geometry bytes per frame with one key frame a GOP, the others at `tol`."""
        ratio = _interp(_RATIO_FINE if fine else _RATIO_COARSE, tol)
        prior = _Growth(*GROWTH_BYTES)
        growth = sum(prior.factor(d) for d in self._distances(0, 0) if d)
        return key * (math.ceil(self.n / self.max_gop) + growth * ratio) / self.n

    def _distances(self, start: int, key: int) -> list[int]:
        """Distance from its key frame of each frame from `start` on (0: a key frame), the
        current GOP's key at `key` and the next ones every max_gop frames."""
        return [(j - key) % self.max_gop for j in range(start, self.n)]

    def _seq_mse(self, frame_mse: float, key_mse: float) -> float:
        keys = math.ceil(self.n / self.max_gop)
        return (keys * key_mse + (self.n - keys) * frame_mse) / self.n

    def _frame_mse(self, tol: float, fine: bool, key_mse: float, s: float) -> float:
        if fine:
            return max(_interp(_MSE_FINE, tol, log=False) * s * s, key_mse)
        return key_mse * _interp(_MSE_COARSE_FACTOR, tol)

    def _ratio(self, tol: float) -> float:
        return _interp(_RATIO_FINE if self._fine else _RATIO_COARSE, tol)

    def _geometry_raw(self, tol: float) -> float:
        return self._key_bytes * self._ratio(tol)

    def _colour_raw(self, qp: int) -> float:
        return self._c16 * 2 ** (-(qp - PROBE_QPS[0]) / self._kappa)

    def _y_raw(self, qp: int) -> float:
        return self._y16 * 2 ** ((qp - PROBE_QPS[0]) / self._lam)

    @staticmethod
    def _scale(scales: dict, key: bool) -> float:
        return (scales[key] if scales[key].seen else scales[True]).factor

    def _keys_left(self) -> int:
        return sum(1 for j in range(self.k, self.n) if j % self.max_gop == 0)

    def _rest_geometry(self) -> float:
        """Geometry bytes the frames left will take, at what the last frames took."""
        keys = self._keys_left()
        pred = self._last_predicted if self._last_predicted else self._geometry_raw(0.0)
        return keys * self._key_bytes + (self._left() - keys) * pred

    def _rest_colour(self, qp: int) -> float:
        keys = self._keys_left()
        return (keys * self._colour_raw(qp) * self._scale(self._colour, True)
                + (self._left() - keys) * self._colour_raw(qp) * self._scale(self._colour, False))

    def _colour_budget(self) -> float:
        return self.budget - self.bytes - self._rest_geometry()

    def _qp_for_rest(self) -> int:
        """The qp which, kept for every frame left, spends what is left of the budget."""
        want = max(self._colour_budget(), 1.0)
        return min(self._qps(),
                   key=lambda q: abs(math.log(self._rest_colour(q) / want)))

    def _qps(self) -> list[int]:
        return self._near(tuple(range(QP_RANGE[0], QP_RANGE[1] + 1)), self.qp, QP_STEP,
                          self.k == 0)

    def _near(self, values, current, step: int, first: bool):
        """The candidates within `step` of the current choice (all of them for the first)."""
        if first:
            return list(values)
        i = min(range(len(values)), key=lambda j: abs(values[j] - current))
        return list(values[max(i - step, 0):i + step + 1])

    def _tolerance(self, per_tolerance, want_total: float, growth: _Growth) -> float:
        """The tolerance of the next frame, so that the predicted frames left, each at what
        `per_tolerance` gives times its position's growth, sum to `want_total`: one level for
        them all (constant quality costs fewer bits than a swinging one), between two
        neighbouring tolerances, the frames alternating between them in the share it asks."""
        dist = self._distances(self.k, self._gop_key)
        weight = max(sum(growth.factor(d) for d in dist if d), 1e-9)
        if self._level is None or abs(self._level * weight / want_total - 1) > LEVEL_BAND:
            self._level = want_total / weight
        lo, hi, p = _bracket([per_tolerance(t) for t in TOLERANCES], self._level)
        if lo == hi:
            return TOLERANCES[lo]
        self._dither += p
        if self._dither >= 0.5:
            self._dither -= 1.0
            return TOLERANCES[lo]
        return TOLERANCES[hi]

    def _tolerance_for_rest(self) -> float:
        keys = sum(1 for d in self._distances(self.k, self._gop_key) if d == 0)
        colour = self.colour_bytes / self.k if self.k else 0.0
        want = self.budget - self.bytes - keys * self._key_bytes - colour * self._left()
        key = self._gop_key_bytes or self._key_bytes
        return self._tolerance(lambda t: key * self._ratio(t), max(want, 1.0), self._growth)

    def _tolerance_for_d1(self) -> float:
        keys = sum(1 for d in self._distances(self.k, self._gop_key) if d == 0)
        want = (_mse_for_psnr(self.t.d1, self.t.peak, True) * self.n - self.d1_sse
                - keys * self._key_mse)
        return self._tolerance(lambda t: self._frame_mse(t, self._fine, self._key_mse,
                                                         self._vs), max(want, 1e-9),
                               self._mse_growth)

    def _qp_for_error(self, want: float, key: bool) -> int:
        scale = self._scale(self._ymse, key)
        return min(self._qps(),
                   key=lambda q: abs(math.log(self._y_raw(q) * scale / max(want, 1e-9))))

    def _mbit(self, bytes_per_frame: float) -> float:
        return bytes_per_frame * 8 * self.fps / 1e6

    # --- frame by frame ---------------------------------------------------------------------
    def _left(self) -> int:
        return max(self.n - self.k, 1)

    def before(self, opts) -> None:
        """Set `opts.tolerance` and `opts.colour_qp` for the next frame."""
        plan = self.plan
        key = (self.k - self._gop_key) % self.max_gop == 0
        if plan.geometry is not None and not key:
            if plan.geometry == "d1":
                self.tolerance = self._tolerance_for_d1()
            else:
                self.tolerance = self._tolerance_for_rest()
            opts.tolerance = self.tolerance
        if plan.colour is not None:
            if not self.k:
                self.qp = plan.qp
            elif plan.colour == "y":
                want = (_mse_for_psnr(self.t.y, 255.0, False) * self.n - self.y_sse) / self._left()
                self.qp = self._qp_for_error(want, key)
            else:
                self.qp = self._qp_for_rest()
            opts.colour_qp = self.qp

    @property
    def _vs(self) -> float:
        return self.plan.voxel_size or 1.0

    def after(self, report, positions: np.ndarray, colours: np.ndarray | None, grid) -> None:
        """Learn from the frame just coded: its FrameReport (with `decoded` when a quality target
        is set), its input positions and the colours of its coded voxels (input order)."""
        key = report.frame_type == 0
        col = report.bytes.get("colour", 0)
        geo = report.total_bytes - col
        plan = self.plan
        d = self.k - self._gop_key
        if key:
            self._gop_key, self._gop_key_bytes, d = self.k, float(geo), 0
            self._key_bytes = float(geo)
        elif plan.geometry is not None:
            self._growth.update(d, geo, self._gop_key_bytes * self._ratio(self.tolerance))
        if not key:
            self._last_predicted = geo
        if plan.colour is not None and col:
            self._colour[key].update(col, self._colour_raw(self.qp))
        if plan.geometry == "d1":
            mse = _d1_mse(positions, _centres(grid, report.decoded[0]))
            if not key:
                self._mse_growth.update(d, mse, self._frame_mse(self.tolerance, self._fine,
                                                                self._key_mse, self._vs))
            self.d1_sse += mse
        if plan.colour == "y":
            mse = _y_mse(colours, report.decoded[1])
            self._ymse[key].update(mse, self._y_raw(self.qp))
            self.y_sse += mse
        self.bytes += report.total_bytes
        self.colour_bytes += col
        self.history.append((self.tolerance, self.qp))
        self.k += 1

    # --- reporting ----------------------------------------------------------------------------
    def finish(self, file_bytes: int) -> None:
        """The stream is written: check the landing on its real size, not the running count."""
        self.file_bytes = file_bytes

    def running(self) -> dict:
        """The running figures and how far they are from the targets (progress, summary)."""
        done = self.bytes if self.file_bytes is None else self.file_bytes
        out = {"mbit_per_s": self._mbit(done / max(self.k, 1))}
        if self.t.bitrate is not None:
            out["bitrate_off"] = out["mbit_per_s"] / self.t.bitrate - 1
        if self.plan.geometry == "d1" and self.k:
            out["d1_db"] = _psnr(self.d1_sse / self.k, self.t.peak, True)
            out["d1_off_db"] = out["d1_db"] - self.t.d1
        if self.plan.colour == "y" and self.k:
            out["y_db"] = _psnr(self.y_sse / self.k, 255.0, False)
            out["y_off_db"] = out["y_db"] - self.t.y
        return out

    def status(self) -> str:
        r = self.running()
        parts = [f"{r['mbit_per_s']:.2f} Mbit/s"]
        if "bitrate_off" in r:
            parts[0] += f" ({100 * r['bitrate_off']:+.1f} %)"
        if "d1_db" in r:
            parts.append(f"D1 {r['d1_db']:.2f} dB ({r['d1_off_db']:+.2f})")
        if "y_db" in r:
            parts.append(f"Y {r['y_db']:.2f} dB ({r['y_off_db']:+.2f})")
        return ", ".join(parts)

    def summary(self) -> dict:
        plan = self.plan
        return {"targets": self.t.as_dict(), "voxel_size": plan.voxel_size,
                "geometry_by": plan.geometry, "colour_by": plan.colour,
                "tolerances": [h[0] for h in self.history] if plan.geometry else None,
                "colour_qps": [h[1] for h in self.history] if plan.colour else None,
                "landed": self.running(), "missed": self.check_landing()}

    def check_landing(self) -> list[str]:
        """One line for each target the whole stream missed by more than its tolerance (±5 %
        of a bitrate, 0.3 dB of a quality): the encoder says so, nothing fails silently."""
        r, out = self.running(), []
        if "bitrate_off" in r and abs(r["bitrate_off"]) > LANDING:
            out.append(f"rate control missed --target-bitrate {self.t.bitrate:g} by "
                       f"{100 * r['bitrate_off']:+.1f} % ({r['mbit_per_s']:.2f} Mbit/s)")
        for q in ("d1", "y"):
            if f"{q}_off_db" in r and abs(r[f"{q}_off_db"]) > 0.3:
                out.append(f"rate control missed --target-{q} by {r[f'{q}_off_db']:+.2f} dB")
        return out


def _centres(grid, voxels: np.ndarray) -> np.ndarray:
    return np.asarray(grid.origin) + voxels.astype(np.float64) * grid.voxel_size


def _d1_mse(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric point-to-point squared error (the worse direction), as pc_error's D1."""
    from scipy.spatial import cKDTree
    da, _ = cKDTree(b).query(a, workers=-1)
    db, _ = cKDTree(a).query(b, workers=-1)
    return max(float(np.mean(da * da)), float(np.mean(db * db)))


def _quantisation_mse(positions: np.ndarray, grid, voxels: np.ndarray) -> float:
    return _d1_mse(positions, _centres(grid, voxels))


def _y_mse(a: np.ndarray, b: np.ndarray) -> float:
    from .metrics.colour import rgb_to_ycbcr_bt709
    d = rgb_to_ycbcr_bt709(a)[:, 0] - rgb_to_ycbcr_bt709(b)[:, 0]
    return float(np.mean(d * d))

"""The public surface: `encode()` and `open()`. The CLIs are thin layers over these."""
from __future__ import annotations

import builtins
import math
import numbers
import time
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path
from typing import Callable, Sequence, Union

import numpy as np

from .errors import InputError, PccodecError
from .ply import PointCloud, read_ply
from .sequence_decoder import SpcReader

FrameLike = Union[str, Path, PointCloud, np.ndarray, tuple]


@dataclass
class EncodeSummary:
    """What encode() did: per-frame reports, the grid, totals."""

    path: Path
    grid: object
    reports: list = field(default_factory=list)
    input_points: int = 0
    bytes: int = 0
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)
    settings: dict = field(default_factory=dict)        # the preset and tool settings used
    rate_control: dict | None = None                     # targets, choices, where it landed
    warnings: list[str] = field(default_factory=list)   # a stage that missed (a rate target)

    @property
    def bits_per_point(self) -> float:
        return 8.0 * self.bytes / max(self.input_points, 1)

    def component_bytes(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.reports:
            for k, v in r.bytes.items():
                out[k] = out.get(k, 0) + v
        return out


@dataclass(frozen=True)
class Segment:
    """encode() codes its frames as frames `first`.. of a stream of `frame_count` frames on
    `grid` (pccodec.scaleout): a key frame first, nothing carried over from the frames before,
    and no frame index or end chunk, which the join writes. `frame_names` (of the whole
    stream) go into the first segment's head."""

    first: int
    frame_count: int
    grid: object
    has_colour: bool
    frame_names: list[str] | None = None


def _as_cloud(f: FrameLike) -> PointCloud:
    if isinstance(f, (str, Path)):
        return read_ply(f)
    if isinstance(f, PointCloud):
        return f
    if isinstance(f, tuple):
        if len(f) != 2:
            raise InputError(f"a frame given as a tuple is (positions, colours), not {len(f)} "
                             "items")
        pos, col = f
    else:
        pos, col = f, None
    try:
        pos = np.asarray(pos, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("positions must be an N×3 array of numbers") from None
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise InputError(f"positions must be N×3, got shape {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise InputError("positions contain NaN or infinity")
    if col is not None:
        col = np.asarray(col)
        if col.shape != pos.shape or col.dtype != np.uint8:
            raise InputError("colours must be an N×3 uint8 array matching the positions")
    return PointCloud(pos, col)


def _frame_names(frames: list) -> list[str] | None:
    """Input file names, when every frame was given as a path."""
    if all(isinstance(f, (str, Path)) for f in frames):
        return [Path(f).name for f in frames]
    return None


def _fps_rational(fps: float | Fraction | tuple[int, int]) -> tuple[int, int]:
    if isinstance(fps, tuple):
        if len(fps) != 2 or not all(isinstance(x, numbers.Integral) for x in fps):
            raise InputError("fps as a tuple must be two integers (numerator, denominator)")
        num, den = fps
    else:
        try:
            fr = Fraction(str(fps)).limit_denominator(1_000_000)
        except ValueError:
            raise InputError(f"--fps must be a positive number, got {fps!r}") from None
        num, den = fr.numerator, fr.denominator
    if num <= 0 or den <= 0 or num >= 1 << 32 or den >= 1 << 32:
        raise InputError("--fps must be a positive number")
    return int(num), int(den)


def _check_numbers(integers: dict[str, object], reals: dict[str, object],
                   optional: tuple[str, ...] = ()) -> None:
    """InputError unless each value is a number (an integer for `integers`; those named in
    `optional` may be None), so that a string or an object in an option is reported as such
    and not as a failed comparison."""
    for kinds, what, named in ((numbers.Integral, "an integer", integers),
                               (numbers.Real, "a number", reals)):
        for name, v in named.items():
            if not isinstance(v, kinds) and not (v is None and name in optional):
                raise InputError(f"{name} must be {what}, got {v!r}")


def encode(frames: Sequence[FrameLike], path: str | Path, *, preset: str | None = None,
           voxel_size: float | None = None, bits: int | None = None,
           fps: float | tuple[int, int] = 30, colour: str | None = None,
           colour_qp: int | None = None, geometry_only: bool = False, intra_only: bool = False,
           skeleton: object = None, tolerance: float | None = None,
           target_bitrate: float | None = None, target_d1: float | None = None,
           target_y: float | None = None, peak: float | None = None,
           motion: str | None = None, reference: str | None = None,
           block_motion: bool | None = None, block_size: int | None = None,
           context_carry: bool | None = None, motion_steps: bool | None = None,
           colour_inter: bool | None = None,
           prune: int | None = None, gop_threshold: float | None = None,
           max_gop: int | None = None, profile: str | None = None, threads: int = 1,
           progress: Callable[..., None] | None = None,
           segment: Segment | None = None) -> EncodeSummary:
    """Encode a sequence of frames into a .spc file.

    frames: PLY paths, `PointCloud`s, N×3 position arrays, or (positions, uint8 colours) pairs.
    preset: a name of pccodec.presets.PRESETS (default "balanced"): the coding-tool settings.
    The preset's options (`motion`, `reference`, `block_motion`, `block_size`,
    `context_carry`, `motion_steps`, `colour_inter`, `prune`, `gop_threshold`, `max_gop`,
    `profile`; None: the preset's value) override it when given; what each does: `spc-encode
    --help`; figures: docs/encoder-presets.md. `profile="fast"`: the fast-decoding profile
    (docs/fast-profile.md), which has no context carry.
    colour: "lossless" or "lossy"; None: lossless unless `colour_qp` > 0 or a target moves it.
    skeleton: a skeleton JSON path or `SkeletonSequence` (per-frame joints in input units); with
    none, predicted frames use skeletons the encoder extracts itself.
    tolerance: lossy predicted geometry, in voxels (Euclidean, at most 8).
    target_bitrate (Mbit/s at `fps`), target_d1, target_y (dB): the encoder chooses the voxel
    size, tolerance and colour qp to land on them (pccodec/rate_control.py); `peak` is D1's
    (default 1023, docs/metrics.md).
    threads: > 1 runs the motion searches of the next `threads` frames while a frame is
    coded (same stream, more memory).
    progress: called as progress(stage, done, total, status), status a short text (frames/s,
    the running bitrate, the distance to a target).
    segment: code the frames as one segment of a longer stream (see `Segment`); the grid and
    colour are the whole stream's, and a skeleton must be given for the segment's frames.
    """
    from .geometry.tolerance import MAX_TOLERANCE
    from .presets import resolve
    from .rate_control import RateController, Targets
    from .sequence_encoder import EncoderOptions, SequenceEncoder
    from .voxelize import choose_grid, merge_duplicates

    t0 = time.perf_counter()
    _check_numbers({"bits": bits, "colour_qp": colour_qp, "threads": threads, "prune": prune,
                    "max_gop": max_gop, "block_size": block_size},
                   {"voxel_size": voxel_size, "tolerance": tolerance,
                    "gop_threshold": gop_threshold, "target_bitrate": target_bitrate,
                    "target_d1": target_d1, "target_y": target_y, "peak": peak},
                   optional=("bits", "colour_qp", "voxel_size", "tolerance", "prune", "max_gop",
                             "block_size", "gop_threshold", "target_bitrate", "target_d1",
                             "target_y", "peak"))
    targets = Targets(target_bitrate, target_d1, target_y,
                      **({} if peak is None else {"peak": float(peak)}))
    _check_targets(targets)
    if colour not in (None, "lossless", "lossy"):
        raise InputError("colour must be 'lossless' or 'lossy'")
    if colour == "lossless" and colour_qp:
        raise InputError("--colour lossless codes colour exactly: drop --colour-qp "
                         f"{colour_qp} or use --colour lossy")
    if colour_qp is not None and not 0 <= colour_qp <= 63:
        raise InputError("--colour-qp must be 0..63")
    if colour == "lossy" and colour_qp == 0:
        raise InputError("lossy colour needs --colour-qp > 0")
    qp = colour_qp if colour_qp is not None else (16 if colour == "lossy" else 0)
    if targets.any() and tolerance is not None and (target_d1 is not None or (
            target_bitrate is not None and (geometry_only or colour == "lossless"))):
        raise InputError("a geometry target chooses the tolerance: drop --tolerance")
    if tolerance is not None and not 0 <= tolerance <= MAX_TOLERANCE:
        raise InputError(f"tolerance must be in [0, {MAX_TOLERANCE:g}]")
    tol = float(tolerance or 0)
    lossy_geometry = bool(tol) or target_d1 is not None or (
        target_bitrate is not None and (geometry_only or colour == "lossless"))
    tools = dict(motion=motion, reference=reference, block_motion=block_motion,
                 block_size=block_size, context_carry=context_carry, motion_steps=motion_steps,
                 colour_inter=colour_inter, prune=prune, gop_threshold=gop_threshold,
                 max_gop=max_gop, profile=profile)
    res = resolve(preset, tools, lossy_geometry=lossy_geometry,
                  lossy_colour=bool(qp) or target_y is not None, target=targets.any())
    if res.tools.profile == "fast":
        if context_carry:
            raise InputError("--context-carry is not a tool of --profile fast (each frame's "
                             "coders start fresh there): drop it")
        res = replace(res, tools=replace(res.tools, context_carry=False))
    st = res.tools
    _check_tools(st, res.reference, tol, lossy_geometry)
    if not 1 <= threads <= 64:
        raise InputError("threads must be 1..64")
    try:
        frames = list(frames)
    except TypeError:
        raise InputError("frames must be a sequence of PLY paths, clouds or arrays") from None
    if not frames:
        raise InputError("no frames to encode")
    clouds = []
    for k, f in enumerate(frames):
        clouds.append(_as_cloud(f))
        if progress:
            progress("read", k + 1, len(frames), "")
    notes = sorted({n for c in clouds for n in c.notes})
    if segment is None:
        has_colour = not geometry_only and all(c.colours is not None for c in clouds)
        if not geometry_only and not has_colour and any(c.colours is not None for c in clouds):
            notes.append("some frames have no colour: colour dropped for the whole sequence")
        first, frame_count, names = 0, len(clouds), _frame_names(frames)
    else:
        has_colour = segment.has_colour
        first, frame_count, names = segment.first, segment.frame_count, segment.frame_names
    fps_q = _fps_rational(fps)
    control = None
    if targets.any() and segment is not None:
        raise InputError("a rate or quality target plans the whole sequence: it cannot be used "
                         "with --segment, --workers or --scheduler")
    if targets.any() and st.profile == "fast":
        # The rate controller's estimates are the default profile's coders.
        raise InputError("a rate or quality target is for the default profile: with --profile "
                         "fast give --colour-qp and --tolerance instead")
    if targets.any():
        control = RateController(targets, len(clouds), fps_q[0] / fps_q[1], st.max_gop)
        plan = control.probe([c.positions for c in clouds],
                             clouds[0].colours if has_colour else None, intra_only=intra_only,
                             voxel_size=voxel_size, bits=bits,
                             tolerance_given=tolerance is not None, colour_mode=colour,
                             colour_qp_given=colour_qp is not None)
        voxel_size = plan.voxel_size
        if plan.colour is not None:
            qp = plan.qp
    grid = (choose_grid([c.positions for c in clouds], voxel_size, bits) if segment is None
            else segment.grid)
    joints_fn, still = None, frozenset()
    if not intra_only and st.motion == "skeleton" and frame_count > 1:
        joints_fn, still = _skeleton_joints(skeleton, clouds, grid, notes, _frame_names(frames))
        still = frozenset(i + first for i in still)
        if joints_fn is not None and first:
            local = joints_fn
            joints_fn = lambda i: local(i - first)  # noqa: E731 (the encoder counts from first)
    opts = EncoderOptions(colour_qp=qp, intra_only=intra_only, motion=st.motion,
                          tolerance=tol, prune=st.prune, block_motion=st.block_motion,
                          block_log2=None if st.block_size is None
                          else st.block_size.bit_length() - 1,
                          gop_threshold=st.gop_threshold, max_gop=st.max_gop,
                          reference=res.reference, context_carry=st.context_carry,
                          motion_steps=st.motion_steps, colour_inter=st.colour_inter,
                          fast=st.profile == "fast",
                          threads=threads,
                          tolerance_tool=control is not None and control.plan.geometry is not None,
                          keep_decoded=control is not None and (target_d1 is not None
                                                                or target_y is not None))
    meta = res.metadata()
    if control is not None:
        meta["targets"] = targets.as_dict()
    path = Path(path)
    summary = EncodeSummary(path, grid, notes=notes, settings=meta)
    try:
        out = builtins.open(path, "wb")
    except OSError as e:
        raise InputError(f"{path}: cannot write: {e.strerror}") from None
    with out:
        enc = SequenceEncoder(out, grid, frame_count, fps_q, has_colour, opts,
                              joints_fn, names, meta, first, still_frames=still)
        if control is not None:     # the headers written, and the frame index to come
            control.bytes = out.tell() + INDEX_BYTES_PER_FRAME * len(clouds)

        def voxels(k: int) -> tuple[np.ndarray, np.ndarray | None]:
            return merge_duplicates(grid.quantise(clouds[k].positions),
                                    clouds[k].colours if has_colour else None)

        # voxelised frames: this one, the next ones, and the one before (a reference)
        ready: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        coded = 0
        try:
            for k, c in enumerate(clouds):
                # The next frames are voxelised now so that their motion searches can start
                # while this frame is coded (threads > 1).
                for a in range(k, min(k + 1 + (threads if threads > 1 else 0), len(clouds))):
                    if a not in ready:
                        ready[a] = voxels(a)
                    if a > k:
                        enc.prefetch(first + a, ready[a][0], {first + j: ready[j][0]
                                                              for j in (a - 2, a - 1)
                                                              if j in ready})
                ready.pop(k - 1, None)
                vox, col = ready[k]
                if control is not None:
                    control.before(enc.opt)
                report = enc.add_frame(vox, col, len(c))
                if control is not None:
                    control.after(report, c.positions, _input_colours(vox, report, col), grid)
                report.decoded = None          # the frame's arrays are not kept
                summary.reports.append(report)
                summary.input_points += len(c)
                coded += report.total_bytes
                if progress:
                    progress("encode", k + 1, len(clouds),
                             _status(k + 1, time.perf_counter() - t0, coded, fps_q, control))
            if segment is None:
                enc.close()
        finally:
            enc.shutdown()
    summary.bytes = path.stat().st_size
    summary.seconds = time.perf_counter() - t0
    if control is not None:
        control.finish(summary.bytes)
        summary.rate_control = control.summary()
        summary.warnings.extend(control.check_landing())
    return summary


# A frame index entry's bytes (docs/bitstream.md §6), counted against a bitrate target
# before the first frame with the headers already written.
INDEX_BYTES_PER_FRAME = 17


def _check_targets(t) -> None:
    if t.bitrate is not None and not (math.isfinite(t.bitrate) and t.bitrate > 0):
        raise InputError("--target-bitrate must be a positive number of Mbit/s")
    for name, v in (("--target-d1", t.d1), ("--target-y", t.y)):
        if v is not None and not (math.isfinite(v) and 0 < v < 200):
            raise InputError(f"{name} must be a PSNR in dB (0 to 200)")
    if not (math.isfinite(t.peak) and t.peak > 0):
        raise InputError("--peak must be a positive number")


def _check_tools(st, reference: str, tolerance: float, lossy_geometry: bool) -> None:
    if st.motion not in ("skeleton", "none"):
        raise InputError("motion must be 'skeleton' or 'none'")
    if reference not in ("key", "previous", "interleaved"):
        raise InputError("reference must be 'key', 'previous' or 'interleaved'")
    if reference != "key" and lossy_geometry:
        # Each decoded frame keeps only what lies within T of its target, so a frame predicted
        # from it starts thinner, and the loss compounds along the GOP (docs/motion-prediction.md).
        what = f"--tolerance {tolerance:g}" if tolerance else "a geometry target"
        raise InputError(f"--reference {reference} is for lossless geometry: with {what} "
                         "each frame would be predicted from one that already lost voxels")
    if st.prune < 0 or st.max_gop < 1 or not st.gop_threshold >= 0:
        raise InputError("prune >= 0, max_gop >= 1 and gop_threshold >= 0 are required")
    if st.block_size not in (None, 8, 16, 32):
        raise InputError("block_size must be 8, 16 or 32 voxels")
    if st.profile not in ("default", "fast"):
        raise InputError("profile must be 'default' or 'fast'")


def _input_colours(vox: np.ndarray, report, colours: np.ndarray | None) -> np.ndarray | None:
    """The input colours of the decoded voxels, in the decoded order (for the Y target): a
    decoded voxel the input lacks (kept by a tolerance) has none, so only lossless geometry
    is measured exactly; the others take their nearest input voxel's."""
    if colours is None or report.decoded is None or report.decoded[1] is None:
        return None
    dec = report.decoded[0]
    keys = _voxel_keys(vox)
    order = np.argsort(keys)
    at = np.minimum(np.searchsorted(keys[order], _voxel_keys(dec)), len(keys) - 1)
    if np.array_equal(keys[order][at], _voxel_keys(dec)):
        return colours[order[at]]
    from scipy.spatial import cKDTree
    _, nearest = cKDTree(vox).query(dec, workers=-1)
    return colours[nearest]


def _voxel_keys(v: np.ndarray) -> np.ndarray:
    v = v.astype(np.int64)
    return (v[:, 0] << 42) | (v[:, 1] << 21) | v[:, 2]


def _status(done: int, seconds: float, coded: int, fps: tuple[int, int], control) -> str:
    if control is not None:
        return f"{done / max(seconds, 1e-9):.2f} frames/s, {control.status()}"
    mbit = coded * 8 * fps[0] / fps[1] / done / 1e6
    return f"{done / max(seconds, 1e-9):.2f} frames/s, {mbit:.2f} Mbit/s"


def _skeleton_joints(skeleton, clouds, grid, notes, names):
    """Per-frame joints in voxel units (a function of the frame index), from a
    file/SkeletonSequence or extracted, and the frames whose extracted skeleton the self-check
    found unusable (coded without skeletal deformation)."""
    from .motion.skeleton_io import SkeletonSequence, read_skeleton_json
    still: list[int] = []
    if skeleton is None:
        from .skeleton import extract_skeletons, selfcheck
        try:
            seq, warns = extract_skeletons([c.positions for c in clouds])
        except PccodecError as e:
            notes.append(f"no skeleton could be extracted ({e}): predicted frames use the key "
                         "frame without deformation")
            return None, still
        notes.extend(str(w) for w in warns)
        still = [i for i, s in enumerate(seq.extra.get("self_check", []))
                 if s < selfcheck.UNUSABLE]
    elif isinstance(skeleton, SkeletonSequence):
        seq = skeleton
    elif isinstance(skeleton, (str, Path)):
        seq = read_skeleton_json(skeleton)
    else:
        raise InputError(f"skeleton must be a JSON path or a SkeletonSequence, not "
                         f"{type(skeleton).__name__}")
    pos = seq.positions
    listed = seq.extra.get("frames")
    if names is not None and isinstance(listed, list) and len(listed) == len(seq) \
            and len(seq) != len(clouds):
        # The skeleton file names its frames: pick the rows of the frames being coded.
        row = {n: k for k, n in enumerate(listed)}
        missing = [n for n in names if n not in row]
        if missing:
            raise InputError(f"skeleton file has no joints for frame {missing[0]}")
        pos = pos[[row[n] for n in names]]
    elif len(seq) != len(clouds):
        raise InputError(f"skeleton has {len(seq)} frames, the sequence {len(clouds)}")
    vox = (pos - np.asarray(grid.origin)) / grid.voxel_size
    return (lambda i: vox[i]), still


def open(path: str | Path | bytes, max_depth: int | None = None,  # noqa: A001
         threads: int = 1) -> SpcReader:
    """Open a .spc stream for decoding: `len()`, iteration, `reader[i]`, `reader.fps`.
    threads > 1 decodes that many frames at once while iterating (same frames, more memory)."""
    return SpcReader(path, max_depth=max_depth, threads=threads)

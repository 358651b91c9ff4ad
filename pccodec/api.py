"""The public surface: `encode()` and `open()`. The CLIs are thin layers over these."""
from __future__ import annotations

import builtins
import time
from dataclasses import dataclass, field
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
        pos, col = f
    else:
        pos, col = f, None
    pos = np.asarray(pos, dtype=np.float64)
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
        num, den = fps
    else:
        fr = Fraction(str(fps)).limit_denominator(1_000_000)
        num, den = fr.numerator, fr.denominator
    if num <= 0 or den <= 0 or num >= 1 << 32 or den >= 1 << 32:
        raise InputError("--fps must be a positive number")
    return int(num), int(den)


def encode(frames: Sequence[FrameLike], path: str | Path, *, voxel_size: float | None = None,
           bits: int | None = None, fps: float | tuple[int, int] = 30,
           colour: str = "lossless", colour_qp: int | None = None,
           geometry_only: bool = False, intra_only: bool = False, motion: str = "skeleton",
           skeleton: object = None, tolerance: float = 0, prune: int = 4,
           block_motion: bool | None = None, block_size: int | None = None,
           reference: str = "key", context_carry: bool = True, motion_steps: bool = True,
           gop_threshold: float = 0.98, max_gop: int = 32, threads: int = 1,
           progress: Callable[[str, int, int], None] | None = None,
           segment: Segment | None = None) -> EncodeSummary:
    """Encode a sequence of frames into a .spc file.

    frames: PLY paths, `PointCloud`s, N×3 position arrays, or (positions, uint8 colours) pairs.
    skeleton: a skeleton JSON path or `SkeletonSequence` (per-frame joints in input units); with
    none, predicted frames use skeletons the encoder extracts itself.
    tolerance: lossy predicted geometry, in voxels (Euclidean, at most 8): predicted voxels
    that close to the target are kept; prune: missed specks of at most this many voxels are
    dropped too (0: every target voxel ends within `tolerance` of the decoded frame).
    block_motion: predicted frames also move blocks of the prediction by searched offsets
    (bitstream 1.3). None (default): on; with a tolerance it saves a third of the bits,
    lossless 1–2 % (docs/motion-prediction.md). False writes streams a 1.0 decoder reads.
    block_size: the blocks' edge in voxels, 8, 16 or 32; None (default): 32 lossless, 16 with
    a tolerance.
    reference: "key" predicts every frame of a GOP from its key frame (frames decode in
    parallel); "previous" predicts each from the frame before (bitstream 1.4), which is nearer
    in time: fewer bits, but a GOP's frames decode one after another; "interleaved" predicts
    each from the frame two before it (bitstream 1.6): two chains, even and odd frames, which
    decode two frames at once, for 3-4 % more bits than "previous".
    context_carry: a predicted frame's geometry coder starts from what its reference frame's
    payload learnt instead of from scratch (bitstream 1.5): lossless, 7–10 % fewer geometry
    bits in predicted frames (docs/geometry-coding.md). False (and motion_steps False) writes
    1.4 or older streams.
    motion_steps: bone motion is sent on steps fitted to the grid (finer than a quarter voxel
    of movement) with each quaternion's w derived (bitstream 1.6): about half the side
    information, which matters on coarse grids (docs/motion-prediction.md). False writes 1.5
    or older streams.
    threads: > 1 runs the motion searches of the next `threads` frames while a frame is
    coded (same stream, more memory).
    progress: called as progress(stage, done, total).
    segment: code the frames as one segment of a longer stream (see `Segment`); the grid and
    colour are the whole stream's, and a skeleton must be given for the segment's frames.
    """
    from .geometry.tolerance import MAX_TOLERANCE
    from .sequence_encoder import EncoderOptions, SequenceEncoder
    from .voxelize import choose_grid, merge_duplicates

    t0 = time.perf_counter()
    if colour not in ("lossless", "lossy"):
        raise InputError("colour must be 'lossless' or 'lossy'")
    if motion not in ("skeleton", "none"):
        raise InputError("motion must be 'skeleton' or 'none'")
    if reference not in ("key", "previous", "interleaved"):
        raise InputError("reference must be 'key', 'previous' or 'interleaved'")
    if reference != "key" and tolerance:
        # Each decoded frame keeps only what lies within T of its target, so a frame predicted
        # from it starts thinner, and the loss compounds along the GOP (docs/motion-prediction.md).
        raise InputError(f"--reference {reference} is for lossless geometry: with --tolerance "
                         "each frame would be predicted from one that already lost voxels")
    qp = colour_qp if colour_qp is not None else (0 if colour == "lossless" else 16)
    if not 0 <= qp <= 63:
        raise InputError("--colour-qp must be 0..63")
    if colour == "lossy" and qp == 0:
        raise InputError("lossy colour needs --colour-qp > 0")
    if not 0 <= tolerance <= MAX_TOLERANCE or prune < 0 or max_gop < 1 or not gop_threshold >= 0:
        raise InputError(f"tolerance in [0, {MAX_TOLERANCE:g}], prune >= 0, max_gop >= 1 and "
                         "gop_threshold >= 0 are required")
    if block_size not in (None, 8, 16, 32):
        raise InputError("block_size must be 8, 16 or 32 voxels")
    if not 1 <= threads <= 64:
        raise InputError("threads must be 1..64")
    frames = list(frames)
    if not frames:
        raise InputError("no frames to encode")
    clouds = []
    for k, f in enumerate(frames):
        clouds.append(_as_cloud(f))
        if progress:
            progress("read", k + 1, len(frames))
    notes = sorted({n for c in clouds for n in c.notes})
    if segment is None:
        grid = choose_grid([c.positions for c in clouds], voxel_size, bits)
        has_colour = not geometry_only and all(c.colours is not None for c in clouds)
        if not geometry_only and not has_colour and any(c.colours is not None for c in clouds):
            notes.append("some frames have no colour: colour dropped for the whole sequence")
        first, frame_count, names = 0, len(clouds), _frame_names(frames)
    else:
        grid, has_colour = segment.grid, segment.has_colour
        first, frame_count, names = segment.first, segment.frame_count, segment.frame_names
    joints_fn = None
    if not intra_only and motion == "skeleton" and frame_count > 1:
        joints_fn = _skeleton_joints(skeleton, clouds, grid, notes, _frame_names(frames))
        if joints_fn is not None and first:
            local = joints_fn
            joints_fn = lambda i: local(i - first)  # noqa: E731 (the encoder counts from first)
    opts = EncoderOptions(colour_qp=qp, geometry_only=geometry_only, intra_only=intra_only,
                          motion=motion, tolerance=float(tolerance), prune=int(prune),
                          block_motion=block_motion is None or bool(block_motion),
                          block_log2=None if block_size is None else block_size.bit_length() - 1,
                          gop_threshold=gop_threshold,
                          max_gop=max_gop, reference=reference,
                          context_carry=bool(context_carry), motion_steps=bool(motion_steps),
                          threads=threads)
    path = Path(path)
    summary = EncodeSummary(path, grid, notes=notes)
    try:
        out = builtins.open(path, "wb")
    except OSError as e:
        raise InputError(f"{path}: cannot write: {e.strerror}") from None
    with out:
        enc = SequenceEncoder(out, grid, frame_count, _fps_rational(fps), has_colour, opts,
                              joints_fn, names, first)

        def voxels(k: int) -> tuple[np.ndarray, np.ndarray | None]:
            return merge_duplicates(grid.quantise(clouds[k].positions),
                                    clouds[k].colours if has_colour else None)

        # voxelised frames: this one, the next ones, and the one before (a reference)
        ready: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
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
                summary.reports.append(enc.add_frame(vox, col, len(c)))
                summary.input_points += len(c)
                if progress:
                    progress("encode", k + 1, len(clouds))
            if segment is None:
                enc.close()
        finally:
            enc.shutdown()
    summary.bytes = path.stat().st_size
    summary.seconds = time.perf_counter() - t0
    return summary


def _skeleton_joints(skeleton, clouds, grid, notes, names):
    """Per-frame joints in voxel units, from a file/SkeletonSequence or extracted."""
    from .motion.skeleton_io import SkeletonSequence, read_skeleton_json
    if skeleton is None:
        from .skeleton import extract_skeletons
        try:
            seq, warns = extract_skeletons([c.positions for c in clouds])
        except PccodecError as e:
            notes.append(f"no skeleton could be extracted ({e}): predicted frames use the key "
                         "frame without deformation")
            return None
        notes.extend(str(w) for w in warns)
    elif isinstance(skeleton, SkeletonSequence):
        seq = skeleton
    else:
        seq = read_skeleton_json(skeleton)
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
    return lambda i: vox[i]


def open(path: str | Path | bytes, max_depth: int | None = None,  # noqa: A001
         threads: int = 1) -> SpcReader:
    """Open a .spc stream for decoding: `len()`, iteration, `reader[i]`, `reader.fps`.
    threads > 1 decodes that many frames at once while iterating (same frames, more memory)."""
    return SpcReader(path, max_depth=max_depth, threads=threads)

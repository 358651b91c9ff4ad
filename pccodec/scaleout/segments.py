"""Segments of a long capture: where they start, and what is done for each — a scan (bounds and
colour, for the grid of the whole stream) and the coding of its frames. Plain functions of
picklable jobs, so that they run the same in this process or on a Dask worker
(docs/scale-out.md)."""
from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..api import Segment, encode
from ..errors import InputError, PccodecError
from ..motion.skeleton_io import SkeletonSequence
from ..ply import read_ply

# Frames read on each side of a segment for its skeleton extraction only: the extractor's
# temporal stages see that far past the cut — the left/right matching carries a limb not seen
# for at most 6 frames, the adjustment's median and second difference reach 2 more — so the
# segment's own frames are not its ends' guesses (docs/scale-out.md, "Skeletons").
SKELETON_OVERLAP = 8

Report = Callable[[int], None]          # frames of the job done so far


def plan(frame_count: int, length: int) -> list[tuple[int, int]]:
    """[first, end) of each segment: `length` frames each, the last one shorter."""
    if length < 1:
        raise InputError("--segment must be at least 1 frame")
    return [(a, min(a + length, frame_count)) for a in range(0, frame_count, length)]


@dataclass(frozen=True)
class ScanResult:
    """What the grid and the colour decision need from a segment's frames."""

    bounds: np.ndarray          # rows whose bounds and integrality are the frames' (see scan)
    all_colour: bool
    any_colour: bool
    input_points: int
    notes: tuple[str, ...]


def scan(files: tuple[str, ...], report: Report | None = None) -> ScanResult:
    """Read the frames once. Their lowest and highest coordinates, plus one point with a
    non-integer coordinate if any has one, give choose_grid() the same grid as all points."""
    rows, all_c, any_c, points, notes = [], True, False, 0, set()
    for k, name in enumerate(files):
        c = read_ply(name)
        pos = c.positions
        if len(pos):
            rows += [pos.min(axis=0), pos.max(axis=0)]
            odd = np.flatnonzero(np.any(pos != np.floor(pos), axis=1))
            if len(odd):
                rows.append(pos[odd[0]])
        all_c &= c.colours is not None
        any_c |= c.colours is not None
        points += len(c)
        notes.update(c.notes)
        if report:
            report(k + 1)
    bounds = np.array(rows, dtype=np.float64).reshape(-1, 3)
    return ScanResult(bounds, all_c, any_c, points, tuple(sorted(notes)))


@dataclass(frozen=True)
class SegmentJob:
    segment: Segment
    files: tuple[str, ...]              # the segment's frames
    before: tuple[str, ...]             # frames read only for the skeleton extraction
    after: tuple[str, ...]
    options: dict                       # encode() keyword options (no grid, skeleton, progress)
    skeleton: SkeletonSequence | None   # the segment's rows of a given skeleton file


@dataclass
class SegmentResult:
    data: bytes                         # the segment file (stream_join.py)
    reports: list
    input_points: int
    notes: list[str]
    # wall-clock read, skeleton, encode; process CPU time, in all and of each; frames read
    seconds: dict[str, float] = field(default_factory=dict)


def encode_segment(job: SegmentJob, report: Report | None = None) -> SegmentResult:
    """Code one segment. An error on a frame is raised with the frame's file name."""
    t0, c0 = time.perf_counter(), time.process_time()
    seg, n = job.segment, len(job.files)
    names = job.before + job.files + job.after
    current = [0]                       # the frame being read or coded, for error messages

    def progress(stage: str, done: int, total: int, status: str = "") -> None:
        if stage == "encode":
            current[0] = len(job.before) + min(done, n - 1)
            if report:
                report(done)

    try:
        clouds = []
        for k, name in enumerate(names):
            current[0] = k
            clouds.append(read_ply(name))
        t_read, c_read = time.perf_counter(), time.process_time()
        current[0] = None               # an extraction error names the segment's frames
        skeleton, notes = _skeleton(job, clouds)
        current[0] = len(job.before)
        t_skel, c_skel = time.perf_counter(), time.process_time()
        own = clouds[len(job.before):len(job.before) + n]
        with tempfile.TemporaryDirectory(prefix="pccodec-seg") as tmp:
            path = Path(tmp) / "segment.spc"
            s = encode(own, path, **job.options, skeleton=skeleton, segment=seg,
                       progress=progress)
            data = path.read_bytes()
    except PccodecError as e:
        if current[0] is None:
            raise
        raise _naming(e, Path(names[current[0]]).name) from None
    secs = {"read": t_read - t0, "skeleton": t_skel - t_read,
            "encode": time.perf_counter() - t_skel, "cpu": time.process_time() - c0,
            "cpu_read": c_read - c0, "cpu_skeleton": c_skel - c_read,
            "cpu_encode": time.process_time() - c_skel, "frames_read": len(names)}
    return SegmentResult(data, s.reports, s.input_points, notes + s.notes, secs)


def _skeleton(job: SegmentJob, clouds: list) -> tuple[SkeletonSequence | None, list[str]]:
    """The segment's joints: the given file's rows, or extracted from the segment and its
    overlap (the rows of the segment's own frames kept)."""
    o = job.options
    if o.get("intra_only") or o.get("motion", "skeleton") != "skeleton" \
            or job.segment.frame_count <= 1:
        return None, []
    if job.skeleton is not None:
        return job.skeleton, []
    from ..skeleton import extract_skeletons
    a, n = job.segment.first, len(job.files)
    lo = a - len(job.before)
    try:
        seq, warns = extract_skeletons([c.positions for c in clouds])
    except PccodecError as e:
        # Without it this segment's stream header would differ from the others'.
        raise InputError(f"frames {a}..{a + n - 1}: no skeleton could be extracted ({e}); "
                         "give --skeleton FILE or --motion none") from None
    rows = seq.positions[len(job.before):len(job.before) + n]
    where = f"skeleton of frames {a}..{a + n - 1} (extracted from {lo}..{lo + len(clouds) - 1})"
    return (SkeletonSequence(rows, seq.units_per_metre, extra=dict(seq.extra)),
            [f"{where}: {w}" for w in warns])


def _naming(e: PccodecError, name: str) -> PccodecError:
    """The error with the frame's file name in front, unless it already names it."""
    if name in str(e):
        return e
    cls = type(e) if isinstance(e, InputError) else InputError
    return cls(f"{name}: {e}")

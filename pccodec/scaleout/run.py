"""A segmented encode: scan, code each segment (here or on a Dask cluster), join
(docs/scale-out.md). `spc-encode --segment/--workers/--scheduler/--resume` is this module.

Segment results go to a store directory as they arrive (`--resume DIR`, else a temporary one):
`seg-<first>.spc`, then `seg-<first>.json` (its reports and a key of everything it depends on)
as the mark that it is complete. A run asked to resume takes every segment whose key matches
and codes only the others. The stream is joined into OUT.spc.part-<pid> and renamed, so an
interrupted run never leaves a partial OUT.spc.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__
from ..api import EncodeSummary, Segment, encode
from ..errors import InputError
from ..presets import DEFAULT_PRESET, preset
from ..motion.skeleton_io import SkeletonSequence, read_skeleton_json
from ..sequence_decoder import SpcReader
from ..sequence_encoder import FrameReport
from ..voxelize import choose_grid
from . import segments as sg
from .cluster import runner
from .stream_join import join_segments


@dataclass
class RunSummary(EncodeSummary):
    """encode()'s summary, and what the segmented run did."""

    segments: int = 0
    reused: int = 0                     # segments taken from the store (--resume)
    restarted: int = 0                  # tasks started again after their worker was lost
    segment_seconds: list[dict] = field(default_factory=list)   # of the segments coded now
    phase_seconds: dict[str, float] = field(default_factory=dict)  # start, scan, encode, join


def encode_segmented(files: list[Path], out: str | Path, *, segment: int | None = None,
                     workers: int | None = None, scheduler: str | None = None,
                     resume: str | Path | None = None, skeleton: str | Path | None = None,
                     voxel_size: float | None = None, bits: int | None = None,
                     progress: Callable[[str, int, int], None] | None = None,
                     **options) -> RunSummary:
    """Encode PLY `files` to `out` in segments of `segment` frames (default: the maximum GOP),
    each one task of `workers` local Dask workers, of the cluster at `scheduler`, or (neither)
    coded here one after another. The output is the same bytes in all three cases. `options`
    are encode()'s."""
    t0 = time.perf_counter()
    _check_options(options)
    names = [os.path.abspath(f) for f in files]    # workers may run in another folder
    max_gop = options.get("max_gop") or preset(options.get("preset") or DEFAULT_PRESET).max_gop
    bounds = sg.plan(len(names), segment or max_gop)
    out = Path(out)
    if resume is not None:
        store = Path(resume)
        try:
            store.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"{store}: cannot create: {e.strerror}") from None
    tmp = tempfile.TemporaryDirectory(prefix="pccodec-segments") if resume is None else None
    store = Path(tmp.name) if tmp else store
    part = out.with_name(f"{out.name}.part-{os.getpid()}")
    try:
        summary, jobs, done = _code(files, names, bounds, store, workers, scheduler, skeleton,
                                    voxel_size, bits, progress, options)
        t_join = time.perf_counter()
        try:
            with open(part, "wb") as f:
                join_segments([_seg_path(store, j) for j in jobs], f)
        except OSError as e:
            raise InputError(f"{out}: cannot write: {e.strerror}") from None
        os.replace(part, out)
        summary.phase_seconds["join"] = time.perf_counter() - t_join
    finally:
        part.unlink(missing_ok=True)
        if tmp:
            tmp.cleanup()
    for i in range(len(jobs)):
        r = done[i]
        summary.reports += r.reports
        summary.input_points += r.input_points
        summary.notes += [x for x in r.notes if x not in summary.notes]
    summary.path = out
    summary.settings = _written_with(out)
    summary.bytes = out.stat().st_size
    summary.seconds = time.perf_counter() - t0
    return summary


def _code(files, names, bounds, store, workers, scheduler, skeleton, voxel_size, bits,
          progress, options):
    """Scan, then code the segments the store does not hold; the summary so far, the jobs and
    every segment's result (its bytes are in the store)."""
    n = len(names)
    t = time.perf_counter()
    run = runner(workers, scheduler)
    phases = {"start": time.perf_counter() - t}
    try:
        t = time.perf_counter()
        stats = _scan(run, store, names, bounds, progress)
        phases["scan"] = time.perf_counter() - t
        grid = choose_grid([s.bounds for s in stats], voxel_size, bits)
        geometry_only = options.get("geometry_only", False)
        has_colour = not geometry_only and all(s.all_colour for s in stats)
        notes = sorted({x for s in stats for x in s.notes})
        if not geometry_only and not has_colour and any(s.any_colour for s in stats):
            notes.append("some frames have no colour: colour dropped for the whole sequence")
        rows = _skeleton_rows(skeleton, files) if skeleton is not None else None
        jobs = [_job(names, a, b, grid, has_colour, options, rows) for a, b in bounds]
        keys = [_segment_key(j, grid) for j in jobs]
        done = {i: r for i, k in enumerate(keys) if (r := _load(store, jobs[i], k)) is not None}
        todo = [i for i in range(len(jobs)) if i not in done]
        summary = RunSummary(Path(), grid, notes=notes, segments=len(jobs), reused=len(done),
                             phase_seconds=phases)
        frames_done = {i: len(jobs[i].files) for i in done}

        def on_progress(k: int, d: int) -> None:
            i = todo[k]
            frames_done[i] = max(frames_done.get(i, 0), d)
            if progress:
                progress("encode", sum(frames_done.values()), n)

        def on_result(k: int, r: sg.SegmentResult) -> None:
            i = todo[k]
            _save(store, jobs[i], keys[i], r)
            r.data = b""                # in the store now: the join reads it from there
            done[i] = r
            summary.segment_seconds.append({"first": jobs[i].segment.first,
                                            "frames": len(jobs[i].files), **r.seconds})
            on_progress(k, len(jobs[i].files))

        if progress:
            progress("encode", sum(frames_done.values()), n)
        t = time.perf_counter()
        run.map(sg.encode_segment, [jobs[i] for i in todo], on_result, on_progress)
        phases["encode"] = time.perf_counter() - t
        summary.restarted = run.restarted
    finally:
        run.close()
    return summary, jobs, done


def _written_with(path: Path) -> dict:
    """The preset and settings the segments recorded (their `meta` chunk, the first one's)."""
    with SpcReader(path) as r:
        meta = r.metadata
    return {k: meta[k] for k in ("preset", "settings", "overridden") if k in meta}


def _check_options(options: dict) -> None:
    """encode()'s own checks of its options, before any frame is read: with no frames it
    checks them all, then stops at the empty list."""
    try:
        encode([], os.devnull, **options)
    except InputError as e:
        if str(e) != "no frames to encode":
            raise


def _scan(run, store: Path, names: list[str], bounds: list[tuple[int, int]], progress
          ) -> list[sg.ScanResult]:
    """Every segment's scan, from the store when its files have not changed."""
    keys = [_key([_identity(x) for x in names[a:b]]) for a, b in bounds]
    got: dict[int, sg.ScanResult] = {}
    for i, (a, _) in enumerate(bounds):
        try:
            d = json.loads((store / f"scan-{a:08d}.json").read_text())
            if d.get("key") == keys[i]:
                got[i] = sg.ScanResult(np.array(d["bounds"], dtype=np.float64).reshape(-1, 3),
                                       d["all_colour"], d["any_colour"], d["input_points"],
                                       tuple(d["notes"]))
        except (OSError, ValueError, KeyError, TypeError):
            pass                         # not scanned yet (or unreadable): scanned again
    todo = [i for i in range(len(bounds)) if i not in got]
    count = {i: bounds[i][1] - bounds[i][0] for i in got}
    total = len(names)

    def on_progress(k: int, d: int) -> None:
        count[todo[k]] = max(count.get(todo[k], 0), d)
        if progress:
            progress("scan", sum(count.values()), total)

    def on_result(k: int, r: sg.ScanResult) -> None:
        i = todo[k]
        got[i] = r
        a = bounds[i][0]
        _write_atomic(store / f"scan-{a:08d}.json", json.dumps(
            {"key": keys[i], "bounds": r.bounds.tolist(), "all_colour": r.all_colour,
             "any_colour": r.any_colour, "input_points": r.input_points,
             "notes": list(r.notes)}).encode())
        on_progress(k, bounds[i][1] - a)

    run.map(_scan_job, [tuple(names[bounds[i][0]:bounds[i][1]]) for i in todo], on_result,
            on_progress)
    return [got[i] for i in range(len(bounds))]


def _scan_job(files: tuple[str, ...], report=None) -> sg.ScanResult:
    return sg.scan(files, report)


def _skeleton_rows(path: str | Path, files: list[Path]) -> SkeletonSequence:
    """The given skeleton file's rows for these frames, as encode() picks them: all of them,
    or, when the file names its frames, the rows of these."""
    seq = read_skeleton_json(path)
    listed = seq.extra.get("frames")
    pos = seq.positions
    if isinstance(listed, list) and len(listed) == len(seq) and len(seq) != len(files):
        row = {x: k for k, x in enumerate(listed)}
        missing = [f.name for f in files if f.name not in row]
        if missing:
            raise InputError(f"skeleton file has no joints for frame {missing[0]}")
        pos = pos[[row[f.name] for f in files]]
    elif len(seq) != len(files):
        raise InputError(f"skeleton has {len(seq)} frames, the sequence {len(files)}")
    return SkeletonSequence(pos, seq.units_per_metre)


def _job(names: list[str], a: int, b: int, grid, has_colour: bool, options: dict,
         rows: SkeletonSequence | None) -> sg.SegmentJob:
    lo, hi = max(0, a - sg.SKELETON_OVERLAP), min(len(names), b + sg.SKELETON_OVERLAP)
    frame_names = [Path(x).name for x in names] if a == 0 else None
    skel = None if rows is None else SkeletonSequence(rows.positions[a:b], rows.units_per_metre)
    return sg.SegmentJob(Segment(a, len(names), grid, has_colour, frame_names),
                         tuple(names[a:b]), tuple(names[lo:a]), tuple(names[b:hi]),
                         dict(options), skel)


def _identity(name: str) -> list:
    try:
        st = os.stat(name)
    except OSError as e:
        raise InputError(f"{name}: cannot read: {e.strerror}") from None
    return [name, st.st_size, st.st_mtime_ns]


def _key(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def _segment_key(job: sg.SegmentJob, grid) -> str:
    """Everything a segment's bytes depend on: code version, options, grid, its frames (and
    those read for its skeleton), its place in the stream."""
    seg = job.segment
    skel = None if job.skeleton is None else hashlib.sha256(
        np.ascontiguousarray(job.skeleton.positions).tobytes()).hexdigest()
    return _key({"version": __version__, "options": job.options, "overlap": sg.SKELETON_OVERLAP,
                 "grid": [grid.origin, grid.voxel_size, grid.bits], "colour": seg.has_colour,
                 "first": seg.first, "count": seg.frame_count, "names": seg.frame_names,
                 "frames": [_identity(x) for x in job.before + job.files + job.after],
                 "skeleton": skel})


def _seg_path(store: Path, job: sg.SegmentJob) -> Path:
    return store / f"seg-{job.segment.first:08d}.spc"


def _save(store: Path, job: sg.SegmentJob, key: str, r: sg.SegmentResult) -> None:
    path = _seg_path(store, job)
    _write_atomic(path, r.data)
    meta = {"key": key, "reports": [dataclasses.asdict(x) for x in r.reports],
            "input_points": r.input_points, "notes": r.notes, "seconds": r.seconds}
    _write_atomic(path.with_suffix(".json"), json.dumps(meta).encode())


def _load(store: Path, job: sg.SegmentJob, key: str) -> sg.SegmentResult | None:
    """A finished segment of the store, when its key matches (the join checks its chunks)."""
    path = _seg_path(store, job)
    try:
        meta = json.loads(path.with_suffix(".json").read_text())
        if meta.get("key") != key or not path.is_file():
            return None
        reports = [FrameReport(**x) for x in meta["reports"]]
        return sg.SegmentResult(b"", reports, meta["input_points"], meta["notes"],
                                meta["seconds"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise InputError(f"{path}: cannot write: {e.strerror}") from None

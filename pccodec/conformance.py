"""The conformance runner: decode every frozen stream of a conformance directory and check it.

A valid stream (`<name>.spc` + `<name>.json` with "frames") must decode to the MD5 of every
frame's canonical form; an invalid one (`<name>.json` with "error") must be rejected with exactly
that `pccodec.errors` class and nothing else. conformance/README.md describes the layout.

Decoder side: imports only the decoder (no encoder module, scipy, open3d or trimesh).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import errors
from .errors import InputError, PccodecError
from .morton import morton_codes
from .sequence_common import DecodedFrame
from .sequence_decoder import MAX_FRAME_THREADS, SpcReader

DEFAULT_DIR = Path(__file__).resolve().parent.parent / "conformance"
PROG = "spc-conformance"


# --- canonical form -----------------------------------------------------------------------
def canonical_bytes(voxels: np.ndarray, colours: np.ndarray | None, level: int) -> bytes:
    """A frame as bytes: points in ascending Morton order (on the 2^level grid), each as
    little-endian u32 x, y, z; then, with colour, u8 r, g, b per point in the same order."""
    v = np.asarray(voxels, dtype=np.int64).reshape(-1, 3)
    order = np.argsort(morton_codes(v), kind="stable")
    out = v[order].astype("<u4").tobytes()
    if colours is not None:
        out += np.asarray(colours, dtype=np.uint8).reshape(-1, 3)[order].tobytes()
    return out


def frame_md5(frame: DecodedFrame) -> str:
    return hashlib.md5(canonical_bytes(frame.voxels, frame.colours, frame.level)).hexdigest()


def positions_md5(frame: DecodedFrame) -> str:
    """MD5 of the frame's input-space positions (docs/bitstream.md §3, §5) in the canonical
    order, each point as three little-endian f64 x, y, z."""
    order = np.argsort(morton_codes(np.asarray(frame.voxels, dtype=np.int64).reshape(-1, 3)),
                       kind="stable")
    return hashlib.md5(np.asarray(frame.positions, dtype="<f8").reshape(-1, 3)[order]
                       .tobytes()).hexdigest()


def frame_record(frame: DecodedFrame, positions: bool = False) -> dict:
    """What a valid stream's description records of one decoded frame (with `positions`, also
    the MD5 of its input-space positions)."""
    rec = {"index": int(frame.index), "points": len(frame), "colour": frame.colours is not None,
           "md5": frame_md5(frame)}
    if positions:
        rec["positions_md5"] = positions_md5(frame)
    return rec


def _order_problem(frame: DecodedFrame) -> str | None:
    """Decoded voxels must come in strictly ascending Morton order (docs/bitstream.md §5, §8)."""
    codes = morton_codes(frame.voxels)
    if len(codes) > 1 and not np.all(codes[1:] > codes[:-1]):
        return f"frame {frame.index}: voxels not in strictly ascending Morton order"
    return None


# --- decoding procedures ------------------------------------------------------------------
def decode_frames(source: str | Path | bytes, max_depth: int | None = None,
                  frames: list[int] | None = None, threads: int = 1) -> list[DecodedFrame]:
    """Decode front to back, or with frames = [a, b] by random access `reader[i]`, a <= i < b
    (with threads > 1: `reader.frames(a, b)`, frame threads from the nearest key frame)."""
    with SpcReader(source, max_depth=max_depth, threads=threads) as reader:
        if frames is None:
            return list(reader)
        a, b = frames
        if threads > 1:
            return list(reader.frames(a, b))
        return [reader[i] for i in range(a, b)]


def decode_everything(source: str | Path | bytes, max_depth: int | None = None,
                      threads: int = 1) -> int:
    """What an invalid stream must fail: open, decode every frame front to back, then every
    frame again by random access when the stream has a frame index. Returns frames decoded."""
    n = 0
    with SpcReader(source, max_depth=max_depth, threads=threads) as reader:
        for _ in reader:
            n += 1
        if reader.index is not None:
            for i in range(len(reader)):
                reader[i]
                n += 1
    return n


# --- checks -------------------------------------------------------------------------------
@dataclass
class Result:
    name: str                 # path relative to the conformance directory, without .json
    kind: str                 # "valid" | "invalid"
    ok: bool
    message: str
    seconds: float


def _describe(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}"


def _decode_options(desc: dict) -> tuple[int | None, list[int] | None]:
    dec = desc.get("decode") or {}
    if not isinstance(dec, dict):
        raise ValueError("'decode' must be an object")
    max_depth, frames = dec.get("max_depth"), dec.get("frames")
    if max_depth is not None and not isinstance(max_depth, int):
        raise ValueError("decode.max_depth must be an integer or null")
    if frames is not None and not (isinstance(frames, list) and len(frames) == 2
                                   and all(isinstance(x, int) for x in frames)):
        raise ValueError("decode.frames must be [first, end) or null")
    return max_depth, frames


def check_valid(spc: Path, desc: dict, threads: int = 1) -> str | None:
    """None when the stream decodes to its recorded frames, else what differs."""
    max_depth, frames = _decode_options(desc)
    want = desc["frames"]
    got = decode_frames(spc, max_depth, frames, threads)
    if len(got) != len(want):
        return f"decoded {len(got)} frames, the description lists {len(want)}"
    for f, w in zip(got, want):
        problem = _order_problem(f)
        if problem:
            return problem
        rec = frame_record(f, "positions_md5" in w)
        for key in ("index", "points", "md5") + (("positions_md5",) if "positions_md5" in w
                                                 else ()):
            if rec[key] != w.get(key):
                return f"frame {w.get('index')}: {key} is {rec[key]}, expected {w.get(key)}"
        if "colour" in w and rec["colour"] != w["colour"]:
            return f"frame {rec['index']}: colour output is {rec['colour']}, expected {w['colour']}"
    return None


def check_invalid(spc: Path, desc: dict, threads: int = 1) -> str | None:
    """None when decoding raises exactly the expected error class, else what happened."""
    want = desc["error"]
    if not (isinstance(getattr(errors, want, None), type)
            and issubclass(getattr(errors, want), PccodecError)):
        raise ValueError(f"'error' must name a class of pccodec.errors, not {want!r}")
    max_depth, _ = _decode_options(desc)
    try:
        n = decode_everything(spc, max_depth, threads)
    except PccodecError as e:
        if type(e).__name__ == want:
            return None
        return f"rejected with {_describe(e)}, expected {want}"
    except Exception as e:  # noqa: BLE001 - a conformance failure to report, not to propagate
        return f"crashed with {_describe(e)} (expected {want})"
    return f"decoded {n} frames without error, expected {want}"


def run_one(json_path: Path, root: Path, threads: int = 1) -> Result:
    name = str(json_path.relative_to(root).with_suffix(""))
    spc = json_path.with_suffix(".spc")
    kind = "?"
    t0 = time.perf_counter()
    try:
        desc = json.loads(json_path.read_text(encoding="utf-8"))
        if not isinstance(desc, dict) or ("error" in desc) == ("frames" in desc):
            raise ValueError("a description has either 'frames' (valid) or 'error' (invalid)")
        kind = "invalid" if "error" in desc else "valid"
        if not spc.is_file():
            raise ValueError(f"{spc.name} is missing")
        check = check_invalid if kind == "invalid" else check_valid
        problem = check(spc, desc, threads)
    except (OSError, ValueError, KeyError, TypeError) as e:
        problem = f"bad description: {_describe(e)}"
    except Exception as e:  # noqa: BLE001 - a valid stream that fails to decode is a finding
        problem = _describe(e)
    return Result(name, kind, problem is None, problem or "ok", time.perf_counter() - t0)


def find_descriptions(root: Path) -> list[Path]:
    """Every description under root: valid streams first (they warm up the numba kernels, so
    the invalid streams' times measure decoding, not compilation), each group by name."""
    found = sorted(root.rglob("*.json"))
    return ([p for p in found if "invalid" not in p.relative_to(root).parts]
            + [p for p in found if "invalid" in p.relative_to(root).parts])


def run(root: Path, on_result=None, threads: int = 1) -> list[Result]:
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: not a directory")
    descs = find_descriptions(root)
    if not descs:
        raise InputError(f"{root}: no stream descriptions (*.json) found")
    results = []
    for p in descs:
        results.append(run_one(p, root, threads))
        if on_result:
            on_result(results[-1])
    return results


# --- command line -------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Decode every frozen .spc stream of a conformance directory: each valid "
                    "stream must decode to the MD5s in its .json description, each stream "
                    "under invalid/ must be rejected with the error class its .json names.",
        epilog="The first run compiles the numba kernels (cached afterwards), so it is slower.\n"
               "Exit status: 0 all passed, 1 a stream failed or the directory is unusable.")
    p.add_argument("dir", nargs="?", type=Path, default=DEFAULT_DIR,
                   help=f"conformance directory (default: {DEFAULT_DIR})")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--quiet", action="store_true", help="print only failures and the summary")
    p.add_argument("--threads", type=int, default=1, metavar="N",
                   help="decode with N frame threads (the results must not change)")
    p.add_argument("--max-seconds", type=float, default=None, metavar="S",
                   help="also fail any invalid stream whose rejection takes longer than S "
                        "seconds (reported either way; the format asks for under 1 s)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)

    def show(r: Result) -> None:
        if (args.max_seconds is not None and r.kind == "invalid" and r.ok
                and r.seconds > args.max_seconds):
            r.ok, r.message = False, f"rejection took {r.seconds:.2f} s > {args.max_seconds} s"
        if args.json or (args.quiet and r.ok):
            return
        status = "PASS" if r.ok else "FAIL"
        detail = "" if r.ok else f": {r.message}"
        print(f"{status} {r.kind:7s} {r.name} ({r.seconds:.2f} s){detail}", flush=True)

    try:
        if not 1 <= args.threads <= MAX_FRAME_THREADS:
            raise InputError(f"--threads must be 1..{MAX_FRAME_THREADS}")
        results = run(args.dir, show, args.threads)
    except PccodecError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 1
    failed = [r for r in results if not r.ok]
    slowest = max((r.seconds for r in results if r.kind == "invalid"), default=0.0)
    if args.json:
        print(json.dumps({"passed": len(results) - len(failed), "failed": len(failed),
                          "slowest_invalid_seconds": round(slowest, 4),
                          "results": [asdict(r) for r in results]}, indent=2))
    else:
        print(f"{PROG}: {len(results) - len(failed)} passed, {len(failed)} failed "
              f"({sum(r.kind == 'valid' for r in results)} valid, "
              f"{sum(r.kind == 'invalid' for r in results)} invalid streams; slowest rejection "
              f"{slowest:.2f} s)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

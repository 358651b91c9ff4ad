#!/usr/bin/env python3
"""Colour benchmark on the real loot frames: the colour payload alone, on the frames' own voxels.

For each frame: lossless colour (bits per point, exactness, encode/decode seconds) and lossy
colour at a list of qps (bits per point, Y/U/V PSNR against the input as pc_error computes it:
BT.709 in float, peak 255, point by point since the voxels are the same). Beside them: DracoPy's colour attribute on the same points (bytes with colour minus
bytes without) and the TMC13 v23 anchors from ../shared/anchors/anchors.csv. For TMC13's lossy
points the table also gives pccodec's colour bytes at the same Y-PSNR (log-linear interpolation
between our qps) and the ratio to TMC13's; their geometry was coarser, so this compares colour
bytes at equal luma quality, not equal point sets (docs/colour-coding.md, "Results").

--sequence codes the frames as one stream instead (the default GOP settings, lossy colour at
each of --qps, qp 0 lossless) against the same frames coded intra (--intra-only), and prints
per qp: colour bytes of key and predicted frames, the sequence Y-PSNR (of the mean MSE over the frames), the
ratio of colour bytes to intra, and the colour coder's CPU seconds per frame, encoding and
decoding, key and predicted frames apart (colour ref_mode 3, inter RAHT, is what predicted
frames gain, docs/colour-coding.md §6.7). --seq-dir DIR takes a generated sequence
(tools/make_sequence.py) instead of loot frames.

Needs ../shared (the loot frames). Examples: tools/bench_colour.py --frames 1:4 --json out.json;
tools/bench_colour.py --sequence --frames 11:31 --qps 38,26
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from tqdm import tqdm

from benchlib import anchors, dump_json, parse_frames, print_table

from pccodec.attributes.colour_decoder import decode_colours
from pccodec.attributes.colour_encoder import (DEFAULT_CHROMA_QP_OFFSET, MAX_CHROMA_QP_OFFSET,
                                               encode_colours, merge_duplicate_colours)
from pccodec.datasets import loot_frame
from pccodec.errors import PccodecError
from pccodec.metrics import compute_metrics
from pccodec.ply import read_ply

DEPTH = 10
DEFAULT_QPS = "16,22,28,34,40,46,52"


def yuv_psnr(vox: np.ndarray, a: np.ndarray, b: np.ndarray) -> list[float]:
    """Y, U, V PSNR of colours b against a on the same voxels, as pc_error computes them (the
    anchors' figures): float YCbCr, not rounded to 8 bits."""
    m = compute_metrics(vox, vox, colours_a=a, colours_b=b, point_to_plane=False, colour=True)
    return [m.colour_psnr(ch) for ch in "yuv"]


def _timed(fn, *args, **kw):
    """(result, wall seconds, CPU seconds of this process): the kernels run on one thread, so the
    CPU time is what the wall time would be on an idle machine."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0, time.process_time() - c0


def bench_frame(i: int, qps: list[int], chroma_offset: int | None, draco: bool) -> list[dict]:
    pc = read_ply(loot_frame(i))
    vox, col = merge_duplicate_colours(np.rint(pc.positions).astype(np.int64), pc.colours)
    n = vox.shape[0]
    frame = f"loot_{i:04d}"
    rows = []
    for qp in [0] + qps:
        payload, enc, enc_cpu = _timed(encode_colours, vox, col, DEPTH, qp=qp,
                                       chroma_qp_offset=chroma_offset)
        out, dec, dec_cpu = _timed(decode_colours, vox, payload, DEPTH)
        y, u, v = yuv_psnr(vox, col, out)
        rows.append({"frame": frame, "codec": "pccodec",
                     "setting": "lossless" if qp == 0 else f"qp {qp}",
                     "qp": qp, "points": n, "colour_bytes": len(payload),
                     "colour_bpp": 8 * len(payload) / n, "y_psnr": y, "u_psnr": u, "v_psnr": v,
                     "enc_s": enc, "dec_s": dec, "enc_cpu_s": enc_cpu, "dec_cpu_s": dec_cpu,
                     "exact": bool(np.array_equal(out, col)) if qp == 0 else None})
    if draco:
        rows.append(draco_row(frame, vox, col))
    return rows


def draco_row(frame: str, vox: np.ndarray, col: np.ndarray) -> dict:
    import DracoPy
    lo = vox.min(axis=0)
    bits = max(int(np.ceil(np.log2(float((vox.max(axis=0) - lo).max()) + 1))), 1)
    kw = dict(quantization_bits=bits, compression_level=7,
              quantization_range=float((1 << bits) - 1), quantization_origin=lo.tolist())
    pts = vox.astype(np.float32)
    geo = len(DracoPy.encode(pts, **kw))
    both, enc, enc_cpu = _timed(DracoPy.encode, pts, colors=col, **kw)
    return {"frame": frame, "codec": "draco (DracoPy)", "setting": f"{bits}-bit grid, cl 7",
            "qp": None, "points": len(vox), "colour_bytes": len(both) - geo,
            "colour_bpp": 8 * (len(both) - geo) / len(vox), "y_psnr": float("inf"),
            "enc_s": enc, "enc_cpu_s": enc_cpu, "exact": None}


def tmc13_rows(frames: list[str], ours: list[dict]) -> list[dict]:
    """The TMC13 colour anchors of these frames, with our bytes at the same Y-PSNR."""
    rows = []
    for a in anchors():
        if a["frame"] not in frames or not a["codec"].startswith("tmc13") or not a["colour_bytes"]:
            continue
        n = int(a["points"])
        y = float(a["y_psnr"]) if a["y_psnr"] else None
        r = {"frame": a["frame"], "codec": "tmc13-v23 (anchor)", "setting": a["setting"],
             "points": n, "colour_bytes": int(a["colour_bytes"]),
             "colour_bpp": 8 * int(a["colour_bytes"]) / n, "y_psnr": y}
        mine = sorted((o["y_psnr"], o["colour_bytes"]) for o in ours
                      if o["frame"] == a["frame"] and o["codec"] == "pccodec" and o["qp"])
        if y is not None and np.isfinite(y) and len(mine) >= 2 and mine[0][0] <= y <= mine[-1][0]:
            ps = np.array([m[0] for m in mine])
            lb = np.log(np.array([m[1] for m in mine], dtype=float))
            at = float(np.exp(np.interp(y, ps, lb)))
            r["pccodec_bytes_at_y"] = at
            r["ratio"] = at / r["colour_bytes"]
        rows.append(r)
    return rows


class _ColourTimer:
    """CPU seconds spent in the sequence pipeline's colour encoder and decoder, per frame type
    (a predicted frame's payload has ref_mode ≠ 0 or a reference given)."""

    def __init__(self) -> None:
        self.cpu = {"enc key": [], "enc predicted": [], "dec key": [], "dec predicted": []}
        self._saved = []

    def __enter__(self):
        from pccodec import sequence_decoder, sequence_encoder
        for mod, name, side in ((sequence_encoder, "encode_colours", "enc"),
                                (sequence_decoder, "decode_colours", "dec")):
            fn = getattr(mod, name)
            self._saved.append((mod, name, fn))
            setattr(mod, name, self._wrap(fn, side))
        return self

    def _wrap(self, fn, side):
        def timed(*args, **kw):
            c0 = time.process_time()
            out = fn(*args, **kw)
            kind = "predicted" if kw.get("reference") is not None else "key"
            self.cpu[f"{side} {kind}"].append(time.process_time() - c0)
            return out
        return timed

    def __exit__(self, *exc):
        for mod, name, fn in self._saved:
            setattr(mod, name, fn)


def _sorted_colours(voxels: np.ndarray, colours: np.ndarray) -> np.ndarray:
    return colours[np.lexsort(voxels.T[::-1])]


def bench_sequence(files: list, qps: list[int], tmp: str, quiet: bool) -> list[dict]:
    """Rows of the --sequence mode: per qp, intra-only and the default (predicted) stream."""
    import pccodec
    inputs = []
    for f in files:
        pc = read_ply(f)
        vox, col = merge_duplicate_colours(np.rint(pc.positions).astype(np.int64), pc.colours)
        inputs.append(rgb_to_ycbcr_bt709(_sorted_colours(vox, col))[:, 0])
    rows = []
    for qp in qps:
        for name, opts in (("intra", {"intra_only": True}), ("predicted (default)", {})):
            path = f"{tmp}/s.spc"
            with _ColourTimer() as enc_t:
                s = pccodec.encode(files, path, colour="lossy" if qp else "lossless",
                                   colour_qp=qp, **opts)
            mse = []
            with _ColourTimer() as dec_t, pccodec.open(path) as r:
                for f, y in zip(r, inputs):
                    got = rgb_to_ycbcr_bt709(_sorted_colours(f.voxels, f.colours))[:, 0]
                    if got.shape != y.shape:
                        raise SystemExit("bench_colour: decoded points differ from the input")
                    mse.append(float(np.mean((got - y) ** 2)))
            key = [r.bytes.get("colour", 0) for r in s.reports if r.frame_type == 0]
            pred = [r.bytes.get("colour", 0) for r in s.reports if r.frame_type != 0]
            row = {"qp": qp, "config": name, "frames": len(files),
                   "gop": "".join("K" if r.frame_type == 0 else "p" for r in s.reports),
                   "colour_bytes": sum(key) + sum(pred), "key_bytes": sum(key),
                   "pred_bytes": sum(pred),
                   "key_per_frame": sum(key) / max(len(key), 1),
                   "pred_per_frame": sum(pred) / len(pred) if pred else None,
                   "y_psnr": (float(10 * np.log10(255 ** 2 / np.mean(mse))) if np.mean(mse)
                              else float("inf")),
                   "points": s.input_points}
            for k in enc_t.cpu:
                v = (enc_t if k.startswith("enc") else dec_t).cpu[k]
                row[k.replace(" ", "_") + "_cpu"] = float(np.mean(v)) if v else None
            rows.append(row)
            if not quiet:
                print(f"  qp {qp} {name}: {row['colour_bytes']:,} colour B, "
                      f"{row['y_psnr']:.2f} dB, GOPs {row['gop']}", file=sys.stderr)
        intra = rows[-2]
        rows[-1]["vs_intra"] = rows[-1]["colour_bytes"] / intra["colour_bytes"]
        rows[-1]["pred_vs_intra"] = (rows[-1]["pred_per_frame"] / intra["key_per_frame"]
                                     if rows[-1]["pred_per_frame"] else None)
    return rows


SEQUENCE_COLUMNS = [("qp", "qp", "d"), ("config", "config", "s"), ("gop", "GOPs", "s"),
                    ("colour_bytes", "colour B", "d"), ("key_per_frame", "key B/fr", ".0f"),
                    ("pred_per_frame", "pred B/fr", ".0f"), ("y_psnr", "Y dB", ".2f"),
                    ("vs_intra", "vs intra", ".3f"), ("pred_vs_intra", "pred/intra fr", ".3f"),
                    ("enc_key_cpu", "enc K cpu s", ".2f"),
                    ("enc_predicted_cpu", "enc P cpu s", ".2f"),
                    ("dec_key_cpu", "dec K cpu s", ".2f"),
                    ("dec_predicted_cpu", "dec P cpu s", ".2f")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_colour", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", default="1:4", help="loot frames, e.g. 1:4 (1..3) or 1,5,9")
    ap.add_argument("--qps", default=DEFAULT_QPS,
                    help=f"comma-separated lossy qps (default {DEFAULT_QPS}); '' for none")
    ap.add_argument("--chroma-qp-offset", type=int, default=None,
                    help="chroma qp minus luma qp for the lossy runs (default: the encoder's, "
                         f"{DEFAULT_CHROMA_QP_OFFSET} up to qp 28 rising to "
                         f"{MAX_CHROMA_QP_OFFSET} at qp 40)")
    ap.add_argument("--no-draco", action="store_true", help="skip DracoPy")
    ap.add_argument("--sequence", action="store_true",
                    help="code the frames as a stream (default GOPs) against intra-only, at "
                         "each of --qps (e.g. 38,26: about 33 and 38 dB on loot; 0: lossless)")
    ap.add_argument("--seq-dir", metavar="DIR",
                    help="with --sequence: a generated sequence folder (frame_*.ply) instead "
                         "of loot frames")
    ap.add_argument("--json", metavar="FILE", help="write all rows as JSON")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    try:
        frames = parse_frames(a.frames)
        qps = [int(q) for q in a.qps.split(",") if q.strip()]
    except ValueError as e:
        print(f"bench_colour: error: bad --frames or --qps ({e})", file=sys.stderr)
        return 2
    if a.sequence:
        import tempfile
        from pathlib import Path
        files = (sorted(Path(a.seq_dir).glob("frame_*.ply")) if a.seq_dir
                 else [loot_frame(i) for i in frames])
        if not files or any(f is None for f in files):
            print("bench_colour: error: no frames (loot not available or empty --seq-dir)",
                  file=sys.stderr)
            return 2
        try:
            with tempfile.TemporaryDirectory() as td:
                rows = bench_sequence(files, qps, td, a.quiet)
        except PccodecError as e:
            print(f"bench_colour: error: {e}", file=sys.stderr)
            return 1
        print(f"{a.seq_dir or 'loot ' + a.frames}: {len(files)} frames, "
              f"command: {' '.join(sys.argv)}")
        print_table(rows, SEQUENCE_COLUMNS)
        dump_json(rows, a.json)
        return 0
    if loot_frame(frames[0]) is None:
        print("bench_colour: error: the shared loot frames are not available", file=sys.stderr)
        return 2
    try:
        # warm-up: compile or load every kernel once, so the timings measure coding
        pc = read_ply(loot_frame(frames[0]))
        small = np.rint(pc.positions[:3000]).astype(np.int64)
        for qp in (0, 30):
            decode_colours(small, encode_colours(small, pc.colours[:3000], DEPTH, qp=qp), DEPTH)
        rows = []
        for i in tqdm(frames, desc="frames", disable=a.quiet or not sys.stderr.isatty()):
            rows += bench_frame(i, qps, a.chroma_qp_offset, not a.no_draco)
    except PccodecError as e:
        print(f"bench_colour: error: {e}", file=sys.stderr)
        return 1
    names = sorted({r["frame"] for r in rows})
    rows += tmc13_rows(names, rows)
    print_table(rows, [("frame", "frame", "s"), ("codec", "codec", "s"),
                       ("setting", "setting", "s"),
                       ("colour_bytes", "colour B", "d"), ("colour_bpp", "colour bpp", ".4f"),
                       ("y_psnr", "Y dB", ".2f"), ("u_psnr", "U dB", ".2f"),
                       ("v_psnr", "V dB", ".2f"), ("enc_cpu_s", "enc cpu s", ".2f"),
                       ("dec_cpu_s", "dec cpu s", ".2f"), ("exact", "exact", ""),
                       ("pccodec_bytes_at_y", "ours B @Y", ".0f"), ("ratio", "ours/TMC13", ".2f")])
    dump_json(rows, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

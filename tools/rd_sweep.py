#!/usr/bin/env python3
"""Rate–distortion sweep: our codec at several operating points, Draco on the same frames, the
shared anchors; tables (CSV/JSON), PNG plots, BD-rates and an optional markdown section."""
from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TOOLS = Path(__file__).resolve().parent
ROOT = TOOLS.parent
for p in (str(ROOT), str(TOOLS)):
    if p not in sys.path:
        sys.path.insert(0, p)

import numpy as np  # noqa: E402

from pccodec.datasets import loot_frame, shared_dir  # noqa: E402
from pccodec.errors import InputError, PccodecError  # noqa: E402
from pccodec.metrics import compute_metrics, estimate_normals  # noqa: E402
from pccodec.metrics.rdtable import json_safe, read_table, write_csv  # noqa: E402
from pccodec.ply import PointCloud, read_ply, write_ply  # noqa: E402

NAME = "rd_sweep"

DEFAULT_POINTS = ("voxel_size=8,colour=lossy,colour_qp=40;"
                  "voxel_size=4,colour=lossy,colour_qp=32;"
                  "voxel_size=2,colour=lossy,colour_qp=24;"
                  "voxel_size=1,colour=lossy,colour_qp=16;"
                  "voxel_size=1")
DEFAULT_DRACO_QP = "6,7,8,9,10"
# The shared anchors' TMC13 v23 lossy geometry: its positionQuantizationScale values and the
# CTC octree configuration they list (../shared/anchors/README.md), geometry only.
DEFAULT_TMC3_SCALES = "0.125,0.25,0.5,0.75,0.875,0.9375"
TMC3_CONFIG = ("--trisoupNodeSizeLog2=0", "--mergeDuplicatedPoints=1",
               "--neighbourAvailBoundaryLog2=8", "--intra_pred_max_node_size_log2=6",
               "--inferredDirectCodingMode=1", "--maxNumQtBtBeforeOt=4", "--minQtbtSizeLog2=0",
               "--planarEnabled=0", "--disableAttributeCoding=1")

DESCRIPTION = f"""\
Encode a sequence with pccodec at a list of operating points, decode it, and measure every frame
with pccodec.metrics (pc_error's D1, D2, Y/U/V PSNR, peak --peak). DracoPy (compression level 7)
codes the same frames, both with its own -qp quantisation (the settings of the shared anchors)
and on the grids of our voxel sizes. Writes to OUT:
  rd_table.csv / .json   one row per codec and operating point: bits per input point in total and
                         per component, D1/D2/Y/U/V PSNR (of the mean MSE over frames), encode/decode fps
  rd_frames.csv          one row per frame: type, bytes per component, PSNRs
  rd_d1.png rd_d2.png rd_y.png   RD curves (ours, Draco, TMC13/Draco anchors when on loot)
  frame_bits.png         bits of each frame per component, key frames marked: the GOP structure
  bd.json                BD-rates against Draco, TMC13 (--tmc3) and the anchors (also printed)
With --tmc3 BIN, a TMC13 encoder/decoder (tmc3, e.g. built from MPEG's mpeg-pcc-tmc13 v23) codes
the same frames' geometry at the shared anchors' scales and configuration, frame by frame (all
intra), as the curve "tmc3 geometry (run here)": the anchors' figures for frames that have none.
An operating point is a comma-separated list of pccodec.encode() options, points are separated
by ';' (e.g. "voxel_size=2,colour=lossy,colour_qp=24;voxel_size=1,intra_only=true"). The key
curve=NAME puts a point on a named curve (default "spc"). Default points:
  {DEFAULT_POINTS}
"""

EPILOG = """\
examples:
  tools/rd_sweep.py --loot 1:4 -o out/loot                 # loot frames 1..3, default points
  tools/rd_sweep.py /tmp/seq -o out/gen --max-frames 8    # any folder of PLY frames
  tools/rd_sweep.py --loot 1:2 --no-spc -o out/draco       # Draco and anchors only
  tools/rd_sweep.py --loot 1:9 -o out/gop \\
      --points "tolerance=1,curve=inter;tolerance=1,intra_only=true,curve=intra"
  tools/rd_sweep.py --loot 1:4 -o out/loot --markdown docs/results-loot.md
  tools/rd_sweep.py /tmp/walk -o out/tmc --no-spc --no-draco --geometry-only --tmc3 ~/tmc3
Timings are wall-clock on whatever else the machine is doing: read them as rough.
"""

COMPONENTS = ("geometry", "colour", "motion", "other")
QUALITY = ("d1_psnr", "d2_psnr", "y_psnr", "u_psnr", "v_psnr")
TABLE_COLUMNS = ("curve", "codec", "setting", "frames", "input_points", "bytes", "bpp",
                 "non_colour_bpp", *(f"{c}_bpp" for c in COMPONENTS), *QUALITY, "d1_mse",
                 "d2_mse", "key_frames", "enc_fps", "dec_fps")
FRAME_COLUMNS = ("curve", "codec", "setting", "frame", "type", "input_points", "decoded_points",
                 "bytes", *(f"{c}_bytes" for c in COMPONENTS), *QUALITY, "d1_mse", "d2_mse")


# --- inputs ------------------------------------------------------------------------------------

def parse_range(spec: str) -> list[int]:
    """'1:4' → [1, 2, 3]; '5' → [5]; '1,3,7' → [1, 3, 7]."""
    try:
        if ":" in spec:
            a, b = spec.split(":")
            return list(range(int(a), int(b)))
        return [int(x) for x in spec.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--loot {spec!r}: expected A:B (B excluded) or a list like 1,2,5") \
            from None


def input_paths(a: argparse.Namespace) -> tuple[list[Path], str]:
    if a.loot:
        paths = []
        for i in parse_range(a.loot):
            p = loot_frame(i)
            if p is None:
                raise InputError(f"loot frame {i} is not available (no ../shared/data/loot)")
            paths.append(p)
        label = f"loot frames {a.loot}"
    else:
        if not a.inputs:
            raise InputError("give PLY files or a folder of them, or --loot A:B")
        paths = []
        for s in a.inputs:
            p = Path(s)
            if p.is_dir():
                found = sorted(p.glob("*.ply"))
                if not found:
                    raise InputError(f"{p}: folder has no .ply files")
                paths.extend(found)
            elif p.exists():
                paths.append(p)
            else:
                raise InputError(f"{p}: no such file or folder")
        label = ", ".join(a.inputs)
    if a.max_frames:
        paths = paths[:a.max_frames]
    return paths, label


def parse_points(spec: str) -> list[dict]:
    """'k=v,k=v;k=v' → [{k: v, ...}, ...] with ints, floats and booleans converted."""
    points = []
    for chunk in (c.strip() for c in spec.split(";")):
        if not chunk:
            continue
        opts = {}
        for kv in (x.strip() for x in chunk.split(",")):
            if "=" not in kv:
                raise InputError(f"operating point {chunk!r}: {kv!r} is not KEY=VALUE")
            k, v = (t.strip() for t in kv.split("=", 1))
            if v.lower() in ("true", "false"):
                opts[k] = v.lower() == "true"
            else:
                try:
                    opts[k] = int(v)
                except ValueError:
                    try:
                        opts[k] = float(v)
                    except ValueError:
                        opts[k] = v
        points.append(opts)
    if not points:
        raise InputError("no operating points given")
    return points


def point_label(opts: dict) -> str:
    return ",".join(f"{k}={v}" for k, v in opts.items() if k != "curve")


# --- measuring ---------------------------------------------------------------------------------

class Reference:
    """The input frames, with the normals D2 needs estimated once per frame."""

    def __init__(self, paths: list[Path], point_to_plane: bool, geometry_only: bool):
        self.paths = paths
        self.clouds = [read_ply(p) for p in paths]
        if geometry_only:
            self.clouds = [PointCloud(c.positions) for c in self.clouds]
        self.normals = [estimate_normals(c.positions) if point_to_plane else None
                        for c in self.clouds]
        self.point_to_plane = point_to_plane
        self.points = sum(len(c) for c in self.clouds)

    def measure(self, i: int, positions: np.ndarray, colours: np.ndarray | None, peak: float
                ) -> dict:
        ref = self.clouds[i]
        use_colour = ref.colours is not None and colours is not None
        m = compute_metrics(ref.positions, positions,
                            colours_a=ref.colours if use_colour else None,
                            colours_b=colours if use_colour else None,
                            normals_a=self.normals[i], peak=peak,
                            point_to_plane=self.point_to_plane, colour=use_colour)
        d = m.as_dict()
        return {k: d[k] for k in (*QUALITY, "d1_mse", "d2_mse")}


def _mean(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    if not vals or len(vals) < len(values):
        return None
    return float(np.mean(vals))


def _mean_psnr(values: list) -> float | None:
    """A sequence's PSNR: the PSNR of its mean per-frame MSE, -10·log10(mean 10^(-PSNR/10)).
    (A plain mean of PSNRs would be infinite as soon as one frame, e.g. a lossless key frame,
    is exact.)"""
    vals = [v for v in values if v is not None]
    if not vals or len(vals) < len(values):
        return None
    m = float(np.mean([10.0 ** (-v / 10.0) for v in vals]))
    return float("inf") if m == 0 else float(-10.0 * np.log10(m))


def summarise(curve: str, codec: str, setting: str, frames: list[dict], total_bytes: int,
              input_points: int, enc_s: float, dec_s: float) -> dict:
    row = {"curve": curve, "codec": codec, "setting": setting, "frames": len(frames),
           "input_points": input_points, "bytes": total_bytes,
           "bpp": 8.0 * total_bytes / input_points}
    for c in COMPONENTS:
        b = sum(f.get(f"{c}_bytes") or 0 for f in frames)
        if c == "other":      # stream header, frame index and end chunk belong to no frame
            b += total_bytes - sum(f["bytes"] for f in frames)
        row[f"{c}_bpp"] = 8.0 * b / input_points if any(f"{c}_bytes" in f for f in frames) \
            else None
    for k in QUALITY:
        row[k] = _mean_psnr([f.get(k) for f in frames])
    for k in ("d1_mse", "d2_mse"):
        row[k] = _mean([f.get(k) for f in frames])
    colour = row["colour_bpp"]
    row["non_colour_bpp"] = None if colour is None else row["bpp"] - colour
    row["key_frames"] = sum(1 for f in frames if str(f.get("type", "")).startswith("key"))
    row["enc_fps"] = len(frames) / enc_s if enc_s > 0 else None
    row["dec_fps"] = len(frames) / dec_s if dec_s > 0 else None
    return row


class CodecUnavailable(PccodecError):
    """pccodec's own encoder or decoder cannot be imported (e.g. not built yet)."""


def _api():
    """pccodec.encode / pccodec.open, or a clear error when the codec is not usable yet."""
    try:
        from pccodec import api
        return api.encode, api.open
    except ImportError as e:
        raise CodecUnavailable(f"pccodec.api cannot be imported ({e}); run with --no-spc to "
                               f"measure Draco and the anchors only") from None


def run_spc(ref: Reference, opts: dict, peak: float, tmp: Path, progress) -> tuple[dict, list]:
    encode, open_stream = _api()
    curve = str(opts.get("curve", "spc"))
    options = {k: v for k, v in opts.items() if k != "curve"}
    setting = point_label(opts)
    path = tmp / "sweep.spc"
    t0 = time.perf_counter()
    known = inspect.signature(encode).parameters
    unknown = sorted(set(options) - set(known) - {"frames", "path"})
    if unknown:
        raise InputError(f"operating point {setting!r}: pccodec.encode() has no option "
                         f"{', '.join(unknown)} (it has {', '.join(list(known)[2:])})")
    try:
        encode(ref.clouds, path, **options)
    except ImportError as e:      # encoder modules load on first use
        raise CodecUnavailable(f"pccodec's encoder cannot be imported ({e}); run with "
                               f"--no-spc to measure Draco and the anchors only") from None
    enc_s = time.perf_counter() - t0
    frames, dec_s = [], 0.0
    with open_stream(path) as reader:
        infos = [reader.frame_info(i) for i in range(len(reader))]
        t0 = time.perf_counter()
        for i, fr in enumerate(reader):       # front to back, as a player would
            dec_s += time.perf_counter() - t0
            info = infos[i]
            row = {"curve": curve, "codec": "spc", "setting": setting, "frame": i,
                   "type": info.get("type"), "input_points": len(ref.clouds[i]),
                   "decoded_points": len(fr), "bytes": info["bytes"],
                   **{f"{c}_bytes": info.get(f"{c}_bytes", 0) for c in COMPONENTS}}
            row.update(ref.measure(i, fr.positions, fr.colours, peak))
            frames.append(row)
            progress()
            t0 = time.perf_counter()
    if len(frames) != len(ref.clouds):
        raise InputError(f"{setting}: decoded {len(frames)} frames of {len(ref.clouds)}")
    total = path.stat().st_size
    path.unlink()
    return summarise(curve, "spc", setting, frames, total, ref.points, enc_s, dec_s), frames


def _dracopy():
    try:
        import DracoPy
    except ImportError:
        raise InputError("DracoPy is not installed: pip install DracoPy, or use --no-draco") \
            from None
    return DracoPy


def run_draco(ref: Reference, qp: int | None, voxel: float | None, peak: float, progress
              ) -> tuple[dict, list]:
    """Draco at -qp (its own bounding-box quantisation) or on the grid of voxel size `voxel`."""
    draco = _dracopy()
    if voxel is not None:
        lo = np.min([c.positions.min(axis=0) for c in ref.clouds], axis=0)
        hi = np.max([c.positions.max(axis=0) for c in ref.clouds], axis=0)
        origin = np.floor(lo / voxel) * voxel
        bits = max(1, int(math.ceil(math.log2((hi - origin).max() / voxel + 1))))
        setting, curve = f"grid voxel_size={voxel:g} ({bits} bits)", "draco (our grid)"
        kw = {"quantization_bits": bits, "quantization_range": float(voxel * ((1 << bits) - 1)),
              "quantization_origin": [float(v) for v in origin]}
    else:
        setting, curve = f"-qp {qp} -cl 7", "draco (-qp)"
        kw = {"quantization_bits": int(qp)}
    frames, enc_s, dec_s, total = [], 0.0, 0.0, 0
    for i, c in enumerate(ref.clouds):
        xyz = c.positions.astype(np.float32)
        t0 = time.perf_counter()
        buf = draco.encode(xyz, compression_level=7, colors=c.colours, **kw)
        t1 = time.perf_counter()
        dec = draco.decode(buf)
        dec_s += time.perf_counter() - t1
        enc_s += t1 - t0
        # Draco does not report bytes per attribute: the geometry-only stream of the same
        # settings gives the geometry part (its position coding does not depend on colour).
        geo = len(buf) if c.colours is None else len(draco.encode(xyz, compression_level=7, **kw))
        pos = np.asarray(dec.points, dtype=np.float64)
        col = None if c.colours is None or dec.colors is None else np.asarray(dec.colors)
        total += len(buf)
        row = {"curve": curve, "codec": "dracopy", "setting": setting, "frame": i, "type": "key",
               "input_points": len(c), "decoded_points": len(pos), "bytes": len(buf),
               "geometry_bytes": geo, "colour_bytes": len(buf) - geo}
        row.update(ref.measure(i, pos, col, peak))
        frames.append(row)
        progress()
    return summarise(curve, "dracopy", setting, frames, total, ref.points, enc_s, dec_s), frames


def run_tmc3(ref: Reference, binary: str, scale: float, peak: float, tmp: Path, progress
             ) -> tuple[dict, list]:
    """TMC13 (tmc3) lossy geometry of every frame at positionQuantizationScale `scale`."""
    curve, setting = "tmc3 geometry (run here)", f"positionQuantizationScale {scale:g}"
    src, stream, rec = tmp / "tmc3_in.ply", tmp / "tmc3.bin", tmp / "tmc3_dec.ply"
    frames, enc_s, dec_s, total = [], 0.0, 0.0, 0
    for i, cloud in enumerate(ref.clouds):
        # tmc3 reads float coordinates only: the frame's positions go through a float PLY
        write_ply(src, np.asarray(cloud.positions, dtype=np.float64))
        t0 = time.perf_counter()
        _tmc3(binary, "--mode=0", f"--uncompressedDataPath={src}",
              f"--compressedStreamPath={stream}", f"--positionQuantizationScale={scale:g}",
              *TMC3_CONFIG)
        t1 = time.perf_counter()
        _tmc3(binary, "--mode=1", f"--compressedStreamPath={stream}",
              f"--reconstructedDataPath={rec}")
        dec_s += time.perf_counter() - t1
        enc_s += t1 - t0
        size = stream.stat().st_size
        total += size
        pos = read_ply(rec).positions
        row = {"curve": curve, "codec": "tmc3", "setting": setting, "frame": i, "type": "key",
               "input_points": len(cloud), "decoded_points": len(pos), "bytes": size,
               "geometry_bytes": size, "colour_bytes": 0}
        row.update(ref.measure(i, pos, None, peak))
        frames.append(row)
        progress()
    return summarise(curve, "tmc3", setting, frames, total, ref.points, enc_s, dec_s), frames


def _tmc3(binary: str, *args: str) -> None:
    try:
        r = subprocess.run([binary, *args], capture_output=True, text=True)
    except OSError as e:
        raise InputError(f"--tmc3 {binary}: cannot run: {e.strerror}") from None
    if r.returncode != 0:
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
        raise InputError(f"tmc3 {args[0]} failed ({r.returncode}): {tail[0]}")


# --- anchors and BD-rates ------------------------------------------------------------------------

def anchor_rows(frame_names: list[str]) -> tuple[list[dict], str | None]:
    """Lossy rows of ../shared/anchors/anchors.csv as curves, when our frames include theirs."""
    sd = shared_dir()
    path = sd / "anchors" / "anchors.csv" if sd else None
    if path is None or not path.exists():
        return [], "no ../shared/anchors/anchors.csv: anchor curves left out"
    out = []
    for r in read_table(path):
        setting = str(r.get("setting", ""))
        if r.get("frame") not in frame_names or "lossless" in setting:
            continue
        pts = r.get("points") or 0
        geo = r.get("geometry_bytes")
        r = dict(r)
        # Bits of everything but colour, to set against geometry-only figures.
        r["non_colour_bpp"] = 8.0 * geo / pts if isinstance(geo, (int, float)) and pts else (
            r.get("bpp") if "colour" not in setting else None)
        if str(r["codec"]).startswith("tmc13") and "RAHT" in setting:
            r["curve"] = f"{r['codec']} geometry+colour (anchor)"
        elif str(r["codec"]).startswith("tmc13"):
            r["curve"] = f"{r['codec']} geometry (anchor)"
        elif "colour" in setting:
            r["curve"] = f"{r['codec']} geometry+colour (anchor)"
        else:
            r["curve"] = f"{r['codec']} geometry (anchor)"
        out.append(r)
    if not out:
        return out, (f"the shared anchors cover no lossy point of these frames "
                     f"({', '.join(frame_names[:3])}...): anchor curves left out")
    covered = sorted({str(r["frame"]) for r in out})
    note = None
    if len(frame_names) > len(covered):
        note = (f"anchor curves are the reference codecs' figures on {', '.join(covered)} "
                f"only; ours are means over {len(frame_names)} frames")
    return out, note


def bd_comparisons(rows: list[dict], anchors: list[dict], best_only: bool = False) -> list[dict]:
    """BD-rate of every spc curve against our Draco runs and the anchors (where they overlap);
    best_only: of the curves' envelopes (bd_rate.py --envelope)."""
    from bd_rate import compare
    results = []
    pool = rows + anchors
    ours = sorted({r["curve"] for r in rows if r["codec"] == "spc"})
    refs = sorted({r["curve"] for r in rows if r["codec"] in ("dracopy", "tmc3")})
    pairs = []
    # Geometry quality against the bits of everything but colour, colour quality against all.
    for test in ours:
        for ref in refs:
            pairs += [(ref, test, "non_colour_bpp", q) for q in ("d1_psnr", "d2_psnr")]
            pairs.append((ref, test, "bpp", "y_psnr"))
        for ref in sorted({r["curve"] for r in anchors}):
            if "geometry+colour" in ref:
                pairs.append((ref, test, "bpp", "y_psnr"))
            else:
                pairs += [(ref, test, "non_colour_bpp", q) for q in ("d1_psnr", "d2_psnr")]
    measured = {(r["curve"], q) for r in pool for q in ("d1_psnr", "d2_psnr", "y_psnr")
                if r.get(q) is not None}
    for ref, test, rate, q in pairs:
        if (ref, q) not in measured or (test, q) not in measured:
            continue                # a quality this sweep did not measure (--no-d2, no colour)
        entry = {"anchor": ref, "test": test, "rate": rate, "quality": q}
        try:
            entry.update(compare(pool, f"curve={ref}", f"curve={test}", rate, q, best_only))
        except PccodecError as e:
            entry["error"] = str(e)
        results.append(entry)
    return results


# --- output ------------------------------------------------------------------------------------

def make_plots(out: Path, rows: list[dict], anchors: list[dict], frames: list[dict],
               envelope: bool = False) -> list[Path]:
    from rd_plot import default_curves, plot_frame_bits, plot_rd
    made = []
    pool = rows + anchors
    geo_skip, all_skip = "geometry+colour (anchor)", "geometry (anchor)"
    for y, rate, name, skip, what in (
            ("d1_psnr", "non_colour_bpp", "rd_d1.png", geo_skip, "all but colour"),
            ("d2_psnr", "non_colour_bpp", "rd_d2.png", geo_skip, "all but colour"),
            ("y_psnr", "bpp", "rd_y.png", all_skip, "all")):
        curves = [(lbl, sel) for lbl, sel in default_curves(pool) if not lbl.endswith(skip)]
        try:
            plot_rd(pool, curves, out / name, x=rate, y=y, envelope=envelope,
                    title=f"{y.split('_')[0].upper()} PSNR against bits per input point ({what})")
            made.append(out / name)
        except InputError:
            pass                   # e.g. no colour in a geometry-only sweep
    spc_frames = [f for f in frames if f["codec"] == "spc"]
    if spc_frames:
        plot_frame_bits(spc_frames, out / "frame_bits.png",
                        title="bits per frame and component (K = key frame)")
        made.append(out / "frame_bits.png")
    return made


def _num(v, fmt: str) -> str:
    if v is None:
        return "-"
    return "inf" if isinstance(v, float) and math.isinf(v) else format(v, fmt)


def markdown(path: Path, command: str, label: str, rows: list[dict], bd: list[dict],
             plots: list[Path], notes: list[str]) -> None:
    rel = lambda p: os.path.relpath(p, path.parent)  # noqa: E731
    lines = [f"## Rate–distortion sweep: {label}", "", "Produced by:", "", "```",
             command, "```", ""]
    lines += [f"- {n}" for n in notes] + ([""] if notes else [])
    lines += ["| curve | setting | frames | bpp | geometry | colour | motion | other | "
              "D1 dB | D2 dB | Y dB | enc fps | dec fps |", "|" + "---|" * 13]
    for r in rows:
        lines.append("| " + " | ".join([
            str(r["curve"]), str(r["setting"]), str(r["frames"]), _num(r["bpp"], ".4f"),
            *(_num(r[f"{c}_bpp"], ".4f") for c in COMPONENTS),
            _num(r["d1_psnr"], ".2f"), _num(r["d2_psnr"], ".2f"), _num(r["y_psnr"], ".2f"),
            _num(r["enc_fps"], ".2f"), _num(r["dec_fps"], ".2f")]) + " |")
    lines += ["", "bpp: bits per input point; the component columns split it (stream headers and "
              "the frame index count as other; Draco's geometry is the size of its geometry-only "
              "stream). PSNRs: pc_error's symmetric values (docs/metrics.md), of the mean MSE over frames. "
              "D1/D2 curves and BD-rates use the bits of everything but colour, Y uses all bits.",
              ""]
    if bd:
        lines += ["| test | anchor | rate | quality | BD-rate | BD-PSNR |",
                  "|---|---|---|---|---|---|"]
        for b in bd:
            if "error" in b:
                res = ("-", f"not computable: {b['error']}")
            else:
                res = (_num(b["bd_rate_percent"], "+.2f") + " %" if b["bd_rate_percent"]
                       is not None else "-",
                       _num(b["bd_psnr_db"], "+.3f") + " dB" if b["bd_psnr_db"] is not None
                       else "-")
            lines.append(f"| {b['test']} | {b['anchor']} | {b['rate']} | {b['quality']} | "
                         f"{res[0]} | {res[1]} |")
        lines.append("")
    for p in plots:
        lines += [f"![{p.stem}]({rel(p)})", ""]
    path.write_text("\n".join(lines), encoding="utf-8")


# --- main --------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=NAME, description=DESCRIPTION, epilog=EPILOG,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inputs", nargs="*", metavar="PLY_OR_DIR",
                    help="frames: PLY files and/or folders of them (sorted by name)")
    ap.add_argument("--loot", metavar="A:B", help="use shared loot frames A..B-1 instead")
    ap.add_argument("--max-frames", type=int, default=0, help="use at most this many frames")
    ap.add_argument("-o", "--out", type=Path, required=True, metavar="DIR", help="output folder")
    ap.add_argument("--points", default=DEFAULT_POINTS, metavar="SPEC",
                    help="our operating points (see above)")
    ap.add_argument("--draco-qp", default=DEFAULT_DRACO_QP, metavar="LIST",
                    help=f"Draco -qp values, its own quantisation (default {DEFAULT_DRACO_QP}; "
                         f"'' for none)")
    ap.add_argument("--draco-voxel", default="auto", metavar="LIST",
                    help="voxel sizes for Draco on our grid (default: those of --points; "
                         "'' for none)")
    ap.add_argument("--include", action="append", default=[], metavar="TABLE",
                    help="add the Draco and TMC13 rows of an earlier rd_table.csv/.json of the "
                         "same frames to the tables, plots and BD-rates instead of re-measuring "
                         "them (repeatable; combine with --no-draco, and without --tmc3 when "
                         "the table has TMC13 rows)")
    ap.add_argument("--tmc3", metavar="BIN",
                    help="also code the frames' geometry with this TMC13 binary (tmc3) at the "
                         "anchors' scales and configuration (see above)")
    ap.add_argument("--tmc3-scales", default=DEFAULT_TMC3_SCALES, metavar="LIST",
                    help=f"TMC13 positionQuantizationScale values (default {DEFAULT_TMC3_SCALES})")
    ap.add_argument("--no-spc", action="store_true", help="skip our codec")
    ap.add_argument("--no-draco", action="store_true", help="skip Draco")
    ap.add_argument("--geometry-only", action="store_true",
                    help="drop colours everywhere (pccodec geometry_only=true, Draco without "
                         "colour)")
    ap.add_argument("--no-d2", action="store_true", help="skip point-to-plane (faster)")
    ap.add_argument("--peak", type=float, default=1023.0,
                    help="geometry PSNR peak (default 1023, for 10-bit grids)")
    ap.add_argument("--markdown", type=Path, metavar="FILE",
                    help="also write a markdown section with the tables and plots")
    ap.add_argument("--envelope", action="store_true",
                    help="BD-rates and plot lines of each curve's best points only (a point is "
                         "left out when another of its curve has at most its rate and at least "
                         "its quality; see tools/bd_rate.py)")
    ap.add_argument("--json", action="store_true", help="print the table and BD-rates as JSON")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    add_cluster_options(ap)
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        return _run(a, argv)
    except PccodecError as e:
        print(f"{NAME}: error: {e}", file=sys.stderr)
        return 1


def _run(a: argparse.Namespace, argv: list[str] | None) -> int:
    paths, label = input_paths(a)
    points = [] if a.no_spc else parse_points(a.points)
    if a.geometry_only:
        points = [{**p, "geometry_only": True} for p in points]
    qps = [] if a.no_draco else [int(q) for q in a.draco_qp.split(",") if q.strip()]
    if a.no_draco or not a.draco_voxel.strip():
        voxels = []
    elif a.draco_voxel == "auto":
        voxels = sorted({float(p["voxel_size"]) for p in points if "voxel_size" in p})
    else:
        voxels = [float(v) for v in a.draco_voxel.split(",") if v.strip()]
    try:
        scales = [float(x) for x in a.tmc3_scales.split(",") if x.strip()] if a.tmc3 else []
    except ValueError:
        raise InputError(f"--tmc3-scales {a.tmc3_scales!r}: not a list of numbers") from None
    if points:
        _api()                    # fail before the slow part if the codec is not there
    a.out.mkdir(parents=True, exist_ok=True)
    log = (lambda *m: None) if a.json else print
    ref = Reference(paths, not a.no_d2, a.geometry_only)
    log(f"{label}: {len(paths)} frames, {ref.points:,} points")

    runs = len(points) + len(qps) + len(voxels) + len(scales)
    bar = None
    if not a.quiet and sys.stderr.isatty():
        from tqdm import tqdm
        bar = tqdm(total=runs * len(paths), unit="frame", desc="sweep", leave=False)
    tick = (lambda: bar.update(1)) if bar else (lambda: None)
    rows, frames, failed = [], [], []
    spc, draco, tmc3 = run_spc, run_draco, run_tmc3
    if a.workers is not None or a.scheduler is not None:
        spc, draco, tmc3 = on_cluster(a, paths, points, qps, voxels, scales, tick)
    with tempfile.TemporaryDirectory(prefix="rd_sweep") as tmp:
        for scale in scales:       # first: a tmc3 that does not run fails before the slow part
            row, fr = tmc3(ref, a.tmc3, scale, a.peak, Path(tmp), tick)
            rows.append(row)
            frames += fr
            log(_row_line(row))
        for opts in points:
            try:
                row, fr = spc(ref, opts, a.peak, Path(tmp), tick)
            except CodecUnavailable:
                raise
            except PccodecError as e:
                # One broken operating point (e.g. a stream our decoder rejects) should not
                # cost the whole sweep: it is reported, left out, and the exit status says so.
                failed.append(f"operating point {point_label(opts)!r} failed: {e}")
                print(f"{NAME}: warning: {failed[-1]}", file=sys.stderr)
                continue
            rows.append(row)
            frames += fr
            log(_row_line(row))
    for qp in qps:
        row, fr = draco(ref, qp, None, a.peak, tick)
        rows.append(row)
        frames += fr
        log(_row_line(row))
    for v in voxels:
        row, fr = draco(ref, None, v, a.peak, tick)
        rows.append(row)
        frames += fr
        log(_row_line(row))
    if bar:
        bar.close()
    included = []
    for t in a.include:
        # Only the other codecs: our own rows are what a re-run measures again.
        got = [r for r in read_table(t) if r.get("codec") in ("dracopy", "tmc3")]
        if not got:
            raise InputError(f"{t}: no Draco or TMC13 rows to include")
        if any(r.get("input_points") != ref.points for r in got):
            raise InputError(f"{t}: its rows are of other frames ({got[0].get('input_points')} "
                             f"input points, these frames have {ref.points})")
        included.append(f"{len(got)} Draco/TMC13 rows taken from {t}, not re-measured")
        rows += got

    names = [p.name.split(".")[0] for p in paths]
    anchors, note = anchor_rows(names) if a.loot else ([], "not loot frames: no anchor curves")
    notes = ([f"geometry PSNR peak {a.peak:g} (--peak)"] + ([note] if note else []) + included
             + failed)
    bd = bd_comparisons(rows, anchors, a.envelope)
    write_csv(a.out / "rd_table.csv", rows, TABLE_COLUMNS)
    (a.out / "rd_table.json").write_text(json.dumps(json_safe({"input": label, "rows": rows}),
                                                    indent=2))
    write_csv(a.out / "rd_frames.csv", frames, FRAME_COLUMNS)
    (a.out / "bd.json").write_text(json.dumps(json_safe(bd), indent=2))
    plots = make_plots(a.out, rows, anchors, frames, a.envelope)
    if a.markdown:
        cmd = "tools/rd_sweep.py " + " ".join(shlex.quote(x) for x in
                                              (argv if argv is not None else sys.argv[1:]))
        markdown(a.markdown, cmd, label, rows, bd, plots, notes)
    status = 1 if failed else 0
    if a.json:
        print(json.dumps(json_safe({"input": label, "rows": rows, "bd": bd, "notes": notes}),
                         indent=2))
        return status
    for n in notes:
        print(f"note: {n}")
    for b in bd:
        head = f"BD {b['test']} vs {b['anchor']} ({b['rate']}, {b['quality']}): "
        if "error" in b:
            print(head + f"not computable: {b['error']}")
        else:
            from bd_rate import format_result
            print(head + format_result(b))
    print(f"wrote {a.out}/rd_table.csv, rd_table.json, rd_frames.csv, bd.json, "
          + ", ".join(p.name for p in plots)
          + (f" and {a.markdown}" if a.markdown else ""))
    if failed:
        print(f"{NAME}: error: {len(failed)} of {len(points)} operating points failed "
              f"(see the notes above)", file=sys.stderr)
    return status


# --- on a Dask cluster (docs/scale-out.md) ------------------------------------------------------

def add_cluster_options(ap: argparse.ArgumentParser) -> None:
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, metavar="N",
                   help="run each codec setting as a task of a local Dask cluster of N worker "
                        "processes (needs pccodec[distributed]); the same tables")
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="the same on an existing Dask cluster (its workers must see the input "
                        "frames at the same paths)")


def on_cluster(a: argparse.Namespace, paths: list[Path], points: list[dict], qps: list[int],
               voxels: list[float], scales: list[float], tick):
    """Every run of the sweep as one task on the cluster, done now; then stand-ins for run_spc,
    run_draco and run_tmc3 that give their results (or raise their errors) in the serial
    order, so the tables are built exactly as in a serial sweep."""
    import logging

    from pccodec.scaleout.cluster import runner
    logging.getLogger("distributed").setLevel(logging.CRITICAL)   # errors come as one line
    if __name__ != "__main__":
        # Workers need not have tools/ on their path: this module travels with its tasks.
        import cloudpickle
        cloudpickle.register_pickle_by_value(sys.modules[__name__])
    spec = ([str(p) for p in paths], not a.no_d2, a.geometry_only, a.peak, a.tmc3)
    jobs = ([("tmc3", x) for x in scales] + [("spc", x) for x in points]
            + [("draco", (x, None)) for x in qps] + [("draco", (None, x)) for x in voxels])
    results: dict[str, tuple] = {}
    run = runner(a.workers, a.scheduler)
    try:
        run.map(_cluster_job, [(spec, kind, x) for kind, x in jobs],
                lambda i, r: results.__setitem__(_job_key(*jobs[i]), r),
                lambda i, done: tick())
    finally:
        run.close()

    def result(key: str):
        status, value = results[key]
        if status == "error":
            raise value
        return value

    return (lambda ref, opts, peak, tmp, progress: result(_job_key("spc", opts)),
            lambda ref, qp, voxel, peak, progress: result(_job_key("draco", (qp, voxel))),
            lambda ref, binary, scale, peak, tmp, progress: result(_job_key("tmc3", scale)))


def _job_key(kind: str, x) -> str:
    return json.dumps([kind, x], sort_keys=True, default=str)


def _cluster_job(job: tuple, report) -> tuple[str, object]:
    """On a worker: one run of the sweep against the frames (read, with their normals, once per
    worker process); a PccodecError comes back as ("error", e), as the serial loop meets it."""
    from pccodec.scaleout.cluster import cached
    (names, point_to_plane, geometry_only, peak, binary), kind, x = job
    ref = cached(("rd_sweep", tuple(names), point_to_plane, geometry_only),
                 lambda: Reference([Path(n) for n in names], point_to_plane, geometry_only))
    count = [0]

    def progress() -> None:
        count[0] += 1
        if report:
            report(count[0])

    try:
        with tempfile.TemporaryDirectory(prefix="rd_sweep") as tmp:
            if kind == "spc":
                return "ok", run_spc(ref, x, peak, Path(tmp), progress)
            if kind == "tmc3":
                return "ok", run_tmc3(ref, binary, x, peak, Path(tmp), progress)
            return "ok", run_draco(ref, x[0], x[1], peak, progress)
    except PccodecError as e:
        return "error", e


def _row_line(r: dict) -> str:
    return (f"{r['curve']:>18} {r['setting']:<44} {r['bpp']:8.4f} bpp"
            f"  D1 {_num(r['d1_psnr'], '.2f'):>6}  D2 {_num(r['d2_psnr'], '.2f'):>6}"
            f"  Y {_num(r['y_psnr'], '.2f'):>6}"
            f"  enc {_num(r['enc_fps'], '.2f')} fps  dec {_num(r['dec_fps'], '.2f')} fps")


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Generate the conformance streams: valid ones from small synthetic sequences encoded with the
current encoder, invalid ones by mutating the valid ones (conformance/README.md).

Frozen streams are never rewritten: a stream whose .spc already exists is kept as it is
(--force rewrites it, allowed only until the first release). Each valid stream's .json records
the MD5 of every decoded frame's canonical form (pccodec.conformance.canonical_bytes); each
invalid stream's .json names the error class every decoder must raise.

  .venv/bin/python tools/make_conformance.py              # add what is missing
  .venv/bin/python tools/make_conformance.py --list       # what it would generate
  .venv/bin/python tools/make_conformance.py --add-invalid crash-1234 --name fuzz-geom-overrun \\
      --error CorruptStreamError --description "found by atheris: ..."
"""
from __future__ import annotations

import argparse
import json
import struct
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import spc_mutate as sm  # noqa: E402

import pccodec  # noqa: E402
from pccodec import conformance  # noqa: E402
from pccodec.bitstream import ids  # noqa: E402
from pccodec.motion.skeleton_io import SkeletonSequence  # noqa: E402
from pccodec.motion.skeleton_model import NUM_JOINTS, PARENTS  # noqa: E402
from pccodec.sequence_common import point_budget  # noqa: E402

VERSION = "1.0"                 # the first version: most streams and every v1.0 base stream
MAXP = ids.MAX_POINTS_PER_FRAME   # the format's point limit (docs/bitstream.md §9)
UNITS_PER_METRE = 40.0          # a body ~70 voxels tall: a few thousand points per frame

# --- synthetic moving body ----------------------------------------------------------------
T_POSE_M = np.array([
    [0.00, 1.45, 0.0],
    [0.18, 1.43, 0.0], [0.45, 1.43, 0.0], [0.70, 1.43, 0.0], [0.80, 1.43, 0.0],
    [-0.18, 1.43, 0.0], [-0.45, 1.43, 0.0], [-0.70, 1.43, 0.0], [-0.80, 1.43, 0.0],
    [0.00, 1.70, 0.0],
    [0.00, 1.20, 0.0], [0.00, 1.00, 0.0],
    [0.10, 0.95, 0.0], [0.10, 0.52, 0.0], [0.10, 0.10, 0.0], [0.10, 0.03, 0.12],
    [-0.10, 0.95, 0.0], [-0.10, 0.52, 0.0], [-0.10, 0.10, 0.0], [-0.10, 0.03, 0.12],
])
RADII_M = np.array([0, .06, .045, .038, .035, .06, .045, .038, .035, .10, .14, .13,
                    .08, .075, .05, .04, .08, .075, .05, .04])
SWING_JOINTS = {1: (0, 0, 1), 2: (0, 0, 1), 5: (0, 0, -1), 6: (0, 0, -1),
                12: (1, 0, 0), 13: (1, 0, 0), 16: (-1, 0, 0), 17: (-1, 0, 0)}


def _rotation(axis, degrees: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    th = np.radians(degrees)
    return np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * (k @ k)


@dataclass
class Body:
    """Points sampled once on capsules around the bones, carried rigidly by each bone."""

    rest: np.ndarray                    # N×3 rest positions (input units)
    bone: np.ndarray                    # N bone (child joint) of each point
    colours: np.ndarray                 # N×3 uint8
    joints: np.ndarray                  # 20×3 rest joints

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Points and joints at time t (frames): arms and legs swing, the body drifts."""
        rot = [np.eye(3)] * NUM_JOINTS
        for j in range(NUM_JOINTS):
            local = _rotation(SWING_JOINTS[j], 14 * np.sin(0.5 * t + j)) if j in SWING_JOINTS \
                else np.eye(3)
            rot[j] = local if PARENTS[j] < 0 else rot[PARENTS[j]] @ local
        posed = self.joints.copy()
        for j in range(1, NUM_JOINTS):
            p = PARENTS[j]
            posed[j] = posed[p] + rot[p] @ (self.joints[j] - self.joints[p])
        pts = np.empty_like(self.rest)
        for b in range(1, NUM_JOINTS):
            m, p = self.bone == b, PARENTS[b]
            pts[m] = posed[p] + (self.rest[m] - self.joints[p]) @ rot[p].T
        drift = np.array([0.6 * t, 0.0, 0.3 * t])
        return pts + drift, posed + drift


def make_body(n: int = 2500, seed: int = 7) -> Body:
    rng = np.random.default_rng(seed)
    joints = T_POSE_M * UNITS_PER_METRE + np.array([40.0, 4.0, 20.0])
    radii = RADII_M * UNITS_PER_METRE
    lengths = np.array([0] + [np.linalg.norm(joints[b] - joints[PARENTS[b]]) + 1
                              for b in range(1, NUM_JOINTS)])
    area = lengths * radii
    bones = rng.choice(NUM_JOINTS, size=n, p=area / area.sum())
    p, q = joints[np.array(PARENTS)[bones]], joints[bones]
    e = q - p
    t = rng.uniform(0, 1, n)[:, None]
    u = np.cross(e, [0.3, 0.5, 0.8])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(e / np.linalg.norm(e, axis=1, keepdims=True), u)
    phi = rng.uniform(0, 2 * np.pi, n)[:, None]
    rest = p + t * e + radii[bones][:, None] * (np.cos(phi) * u + np.sin(phi) * v)
    base = rng.integers(40, 216, size=(NUM_JOINTS, 3))
    colours = np.clip(base[bones] + (60 * t - 30).astype(int), 0, 255).astype(np.uint8)
    return Body(rest, bones, colours, joints)


def body_sequence(frames: int, n: int = 2500) -> tuple[list, SkeletonSequence]:
    body = make_body(n)
    clouds, joints = [], []
    for t in range(frames):
        pts, j = body.pose(float(t))
        clouds.append((pts, body.colours))
        joints.append(j)
    return clouds, SkeletonSequence(np.stack(joints), UNITS_PER_METRE)


def geometry_only(clouds: list) -> list:
    return [c[0] for c in clouds]


# --- the valid streams --------------------------------------------------------------------
@dataclass
class Feature:
    name: str
    description: str
    make: Callable[[], tuple[list, dict]]           # () -> (frames, encode keyword arguments)
    decode: dict = field(default_factory=lambda: {"max_depth": None, "frames": None})
    post: Callable[[bytes], bytes] | None = None    # rewrite the encoded stream
    same_frames: bool = True                        # decodes to the input frames (if lossless)
    version: str = VERSION                          # the bitstream version that added it
    positions: bool = False                         # also record input-space positions

    @property
    def filename(self) -> str:
        return f"v{self.version}-{self.name}.spc"


def _seq(frames, n=2500, **kw):
    # Key-frame references unless a feature names another: the features were written when that
    # was the encoder's default (the balanced preset now predicts from the frame before).
    clouds, skel = body_sequence(frames, n)
    return clouds, {"skeleton": skel, "reference": "key", **kw}


def _sliding_half(tolerance: float = 0.0, **kw):
    """Three frames of a dense body (8-bit grid) whose half beyond its median x slides 1 voxel
    further along z each frame: skinning cannot follow it, block offsets can."""
    clouds, skel = body_sequence(3, 40000)
    out = [clouds[0]]
    for k, (p, c) in enumerate(clouds[1:], 1):
        p = p.copy()
        p[p[:, 0] > np.median(p[:, 0])] += [0.0, 0.0, 1.0 * k]
        out.append((p, c))
    return out, {"skeleton": skel, "voxel_size": 0.5, "gop_threshold": 1.0,
                 "block_motion": True, "tolerance": tolerance, "reference": "key", **kw}


def _integer_frames():
    clouds, _ = body_sequence(2)
    return [np.round(c[0]) for c in clouds], {"voxel_size": 1.0, "intra_only": True}


def _coarse():
    clouds, _ = body_sequence(2)
    return geometry_only(clouds), {"voxel_size": 4.0, "intra_only": True}


def _with_empty():
    clouds, skel = body_sequence(3)
    empty = (np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint8))
    return [clouds[0], empty, clouds[2]], {"voxel_size": 1.0, "motion": "none"}


def _single_point():
    return [(np.array([[3.0, 5.0, 6.0]]), np.array([[200, 10, 90]], dtype=np.uint8)),
            (np.array([[9.0, 1.0, 4.0]]), np.array([[20, 110, 190]], dtype=np.uint8))], \
        {"voxel_size": 1.0, "intra_only": True}


def _single_point_zero_grid():
    return [np.array([[3.0, 5.0, 6.0]])], {"voxel_size": 1.0}


def _max_grid():
    rng = np.random.default_rng(3)
    top = float((1 << 21) - 1)
    pts = np.concatenate([[[0, 0, 0], [top, top, top], [top, 0, 0], [0, top, 0], [0, 0, top]],
                          rng.integers(0, 1 << 21, size=(300, 3))]).astype(np.float64)
    col = rng.integers(0, 256, size=(len(pts), 3), dtype=np.uint8)
    return [(pts, col)], {"voxel_size": 1.0}


def _insert_unknown_chunks(stream: bytes) -> bytes:
    """Unknown ancillary chunks after SHDR, inside a key and a predicted frame, before FIDX;
    frame index and end chunk rewritten to the new offsets."""
    head, chunks = sm.split(stream)
    junk = [sm.RawChunk(b"zzzz", b"ancillary chunk a decoder must skip"),
            sm.RawChunk(b"xTRA", bytes(range(256)) * 3), sm.RawChunk(b"qnil", b"")]
    out = []
    fhdr_seen = 0
    for c in chunks:
        if c.type == b"FIDX":
            out.append(junk[0])
        out.append(c)
        if c.type == b"SHDR":
            out.append(junk[1])
        if c.type == b"FHDR":
            fhdr_seen += 1
            if fhdr_seen in (1, 2):
                out.append(junk[2] if fhdr_seen == 1 else junk[0])
        if c.type == b"GEOM" and fhdr_seen == 2:
            out.append(junk[1])
    return sm.join(head, out, fix_index=True)


def _drop_all_frames(stream: bytes) -> bytes:
    """The same sequence header with frame_count 0, an empty frame index and the end chunk."""
    head, chunks = sm.split(stream)
    shdr = sm.patch(chunks[sm.find(chunks, b"SHDR")], sm.SHDR, "frame_count", 0)
    return sm.join(head, [shdr, sm.RawChunk(b"FIDX", struct.pack("<I", 0)),
                          sm.RawChunk(b"SEND", bytes(8))], fix_index=True)


def _future_minor(stream: bytes) -> bytes:
    head, chunks = sm.split(stream)
    head = head[:9] + bytes([9]) + head[10:]
    at = sm.find(chunks, b"FIDX")
    chunks.insert(at, sm.RawChunk(b"futr", b"an ancillary chunk of a later minor version"))
    return sm.join(head, chunks, fix_index=True)


FEATURES = [
    Feature("geometry-lossless", "Two key frames, geometry only, integer input coded losslessly "
            "with voxel size 1.", _integer_frames),
    Feature("geometry-coarse-voxel", "Two key frames, geometry only, float input on a coarse "
            "grid (voxel size 4).", _coarse),
    Feature("colour-lossless", "Two key frames with lossless colour.",
            lambda: _seq(2, voxel_size=1.0, intra_only=True)),
    Feature("colour-lossy", "Two key frames with lossy colour (colour_qp 8).",
            lambda: _seq(2, voxel_size=1.0, intra_only=True, colour="lossy", colour_qp=8)),
    Feature("lod-intra", "Key frames with colour decoded at level of detail 4 (of the grid's "
            "bits): the occupied level-4 nodes, no colour.",
            lambda: _seq(2, voxel_size=1.0, intra_only=True), {"max_depth": 4, "frames": None}),
    Feature("lod-predicted", "A GOP with predicted frames decoded at level of detail 5: every "
            "frame decoded in full, then coarsened.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0), {"max_depth": 5, "frames": None}),
    Feature("predicted-skeleton", "One GOP: a key frame and predicted frames with skeleton "
            "motion (SKEL, MOTN), lossless geometry and colour.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0)),
    Feature("predicted-short", "A key frame and one predicted frame with skeleton motion and "
            "lossless colour, 800 points: the base of most invalid streams (quick to decode).",
            lambda: _seq(2, n=800, voxel_size=1.0, gop_threshold=1.0)),
    Feature("predicted-tolerance", "Predicted frames with skeleton motion and geometry "
            "tolerance 1 (lossy predicted geometry).",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0, tolerance=1)),
    Feature("predicted-no-motion", "Predicted frames without motion (--motion none): the key "
            "frame itself is the prediction.",
            lambda: _seq(3, voxel_size=1.0, motion="none", gop_threshold=1.0)),
    Feature("several-gops", "Five frames in GOPs of at most two frames.",
            lambda: _seq(5, voxel_size=1.0, gop_threshold=1.0, max_gop=2)),
    Feature("random-access", "Six frames in GOPs of three, decoded by random access from frame "
            "5 (key frame 3, motion of frame 4 replayed) to the end.",
            lambda: _seq(6, voxel_size=1.0, gop_threshold=1.0, max_gop=3),
            {"max_depth": None, "frames": [5, 6]}),
    Feature("zero-point-frame", "Three frames, the middle one empty (zero points).", _with_empty),
    Feature("single-point", "Two key frames of one coloured point each.", _single_point),
    Feature("single-point-zero-grid", "One frame of one point, geometry only, on the "
            "smallest grid the encoder writes (grid_bits 1; the name is older than the fix of "
            "its description): valid/v1.0-grid-bits-0 has a grid of 0 bits.",
            _single_point_zero_grid),
    Feature("zero-frames", "A sequence of no frames: sequence header, empty frame index, end.",
            _integer_frames, post=_drop_all_frames, same_frames=False),
    Feature("max-grid", "One key frame on the largest grid the format allows (grid_bits 21), "
            "with points at the corners.", _max_grid),
    Feature("unknown-chunks", "Predicted frames with unknown ancillary chunks (zzzz, xTRA, "
            "qnil) after SHDR, inside frames and before FIDX: a decoder skips them.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0), post=_insert_unknown_chunks),
    Feature("future-minor", "A stream labelled version 1.9 with an unknown ancillary chunk: a "
            "1.0 decoder accepts any minor version of its major.",
            lambda: _seq(2, voxel_size=1.0, gop_threshold=1.0), post=_future_minor),
    Feature("colour-lossy-lod", "Two key frames with lossy colour (colour_qp 40) in colour "
            "method 2: the finest RAHT levels carry no coefficients (skip_luma, skip_chroma > 0).",
            lambda: _seq(2, voxel_size=1.0, intra_only=True, colour="lossy", colour_qp=40),
            version="1.1"),
    Feature("predicted-lossy-colour", "A key frame and predicted frames with skeleton motion "
            "and lossy colour (colour_qp 34, method 2) coded against the carried colours.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0, colour="lossy", colour_qp=34),
            version="1.1"),
    Feature("colour-lossy-mix", "Two key frames with lossy colour (colour_qp 40) in colour "
            "method 3: skipped finest levels and mixed zero- and one-flag probabilities.",
            lambda: _seq(2, voxel_size=1.0, intra_only=True, colour="lossy", colour_qp=40),
            version="1.2"),
    Feature("predicted-lossy-colour", "A key frame and predicted frames with skeleton motion "
            "and lossy colour (colour_qp 34, method 3) coded against the carried colours.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0, colour="lossy", colour_qp=34),
            version="1.2"),
    Feature("predicted-block-motion", "A GOP of three frames with skeleton motion and lossless "
            "colour whose predictions are refined by block offsets (TOOL_BLOCK_MOTION, chunk "
            "BLKM); half of the body slides where the skinning cannot follow it.",
            _sliding_half, version="1.3"),
    Feature("predicted-tolerance-blocks", "The same frames coded with geometry tolerance 1.8 "
            "and block motion (lossy predicted geometry).",
            lambda: _sliding_half(1.8), version="1.3"),
    Feature("predicted-previous", "One GOP of four frames, each predicted from the frame before "
            "it (TOOL_PREVIOUS_REFERENCE): skeleton motion relative to the reference's own "
            "skeleton (every predicted frame carries a SKEL chunk, whose joints the next frame's "
            "bone motion pivots on), lossless geometry and colour.",
            lambda: _seq(4, voxel_size=1.0, gop_threshold=1.0, reference="previous"),
            version="1.4"),
    Feature("predicted-previous-random-access", "Six frames in GOPs of three, each predicted "
            "from the frame before, decoded by random access from frame 5: key frame 3 and "
            "frame 4 are decoded in full first.",
            lambda: _seq(6, voxel_size=1.0, gop_threshold=1.0, max_gop=3, reference="previous"),
            {"max_depth": None, "frames": [5, 6]}, version="1.4"),
    Feature("predicted-previous-lossy-colour", "Frames predicted from the frame before with "
            "lossy colour (colour_qp 34): each reference carries decoded, not input, colours.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0, colour="lossy", colour_qp=34,
                         reference="previous"), version="1.4"),
    Feature("predicted-previous-no-motion", "Frames predicted from the frame before without "
            "motion (--motion none): the previous frame itself is the prediction.",
            lambda: _seq(3, voxel_size=1.0, motion="none", gop_threshold=1.0,
                         reference="previous"), version="1.4"),
    Feature("predicted-previous-blocks", "The sliding-half frames coded losslessly with block "
            "motion, each predicted from the frame before.",
            lambda: _sliding_half(reference="previous"), version="1.4"),
    Feature("predicted-context-carry", "A GOP of three frames with skeleton motion and "
            "lossless colour whose predicted geometry payloads start from the coder state the "
            "key frame's payload ended with (TOOL_CONTEXT_CARRY), each from its own copy.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0), version="1.5"),
    Feature("predicted-previous-context-carry", "One GOP of four frames, each predicted from "
            "the frame before and its geometry payload starting from the state that frame's "
            "payload ended with: the state is handed down the GOP.",
            lambda: _seq(4, voxel_size=1.0, gop_threshold=1.0, reference="previous"),
            version="1.5"),
    Feature("predicted-previous-context-carry-random-access", "Six frames in GOPs of three, "
            "each predicted from the frame before with context carry, decoded by random access "
            "from frame 5: key frame 3 and frame 4 are decoded in full first, for their states.",
            lambda: _seq(6, voxel_size=1.0, gop_threshold=1.0, max_gop=3, reference="previous"),
            {"max_depth": None, "frames": [5, 6]}, version="1.5"),
    Feature("predicted-tolerance-context-carry", "The sliding-half frames coded with geometry "
            "tolerance 1.8, block motion and context carry (lossy predicted geometry).",
            lambda: _sliding_half(1.8), version="1.5"),
    Feature("predicted-context-carry-fresh", "The sliding-half frames at tolerance 1.8 with "
            "context carry, where frame 2's geometry payload sets FLAG_FRESH: it starts from a "
            "fresh coder state although the stream carries one, while frame 1 carries the key "
            "frame's.", lambda: _sliding_half(1.8), version="1.5"),
    Feature("predicted-motion-steps", "A GOP of three frames with skeleton motion on steps "
            "(TOOL_MOTION_STEPS: x, y, z and t on the encoder's lattice, w derived) and "
            "lossless colour, each frame predicted from the key frame.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0), version="1.6"),
    Feature("predicted-motion-steps-mixed", "The same frames with frame 1's bone motion "
            "re-coded on steps (0, 0) and frame 2's left on the encoder's: each payload's "
            "steps are its own, and both decode to the same transforms as before.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0), post=lambda d: _recode_motion(
                d, (0, 0)), version="1.6"),
    Feature("predicted-previous-motion-steps-random-access", "Six frames in GOPs of three, "
            "each predicted from the frame before with motion on steps, decoded by random "
            "access from frame 5: frame 4's motion is read on its steps first.",
            lambda: _seq(6, voxel_size=1.0, gop_threshold=1.0, max_gop=3, reference="previous"),
            {"max_depth": None, "frames": [5, 6]}, version="1.6"),
    Feature("predicted-tolerance-motion-steps", "The sliding-half frames (8-bit grid, so "
            "coarser steps) with geometry tolerance 1.8, block motion, context carry and "
            "motion on steps.", lambda: _sliding_half(1.8), version="1.6"),
    Feature("predicted-interleaved", "One GOP of six frames, each predicted from the frame two "
            "before it (TOOL_INTERLEAVED_REFERENCE; frames 1 and 2 from the key frame): two "
            "chains, lossless geometry and colour, skeleton motion on steps.",
            lambda: _seq(6, voxel_size=1.0, gop_threshold=1.0, reference="interleaved"),
            version="1.6"),
    Feature("predicted-interleaved-random-access", "Eight frames in GOPs of four, interleaved, "
            "decoded by random access from frame 7: key frame 4 and frame 5 (frame 7's "
            "reference) are decoded, frame 6 (the other chain) need not be.",
            lambda: _seq(8, voxel_size=1.0, gop_threshold=1.0, max_gop=4,
                         reference="interleaved"), {"max_depth": None, "frames": [7, 8]},
            version="1.6"),
]


def _recode_motion(stream: bytes, steps: tuple[int, int]) -> bytes:
    """Re-code the first predicted frame's MOTN (against the identity) on `steps`."""
    from pccodec.motion import motion_syntax as ms

    def edit(p: bytes) -> bytes:
        return ms.write_bone_motion(ms.read_bone_motion(p, None, steps=True), None, steps)
    return _payload_edit(stream, b"MOTN", edit, fix_index=True)


# --- streams that pin rules the first streams left open (issue 28) -------------------------
# Features whose stream is the encoder's output edited where the encoder has no option for
# what the stream must show (a 0-bit grid, a colour method and reference mode it never picks,
# a flag it never sets on a key frame). The edits go through pccodec's own writers.
OLD_TOOLS = {"block_motion": False, "context_carry": False, "motion_steps": False,
             "colour_inter": False}


@contextmanager
def _captured(name: str):
    """The (args, kwargs, result) of every call the sequence decoder makes to its imported
    function `name` while the block runs (decode with one thread: calls in frame order)."""
    from pccodec import sequence_decoder as sd
    original, calls = getattr(sd, name), []

    def spy(*a, **k):
        out = original(*a, **k)
        calls.append((a, k, out))
        return out
    setattr(sd, name, spy)
    try:
        yield calls
    finally:
        setattr(sd, name, original)


def _decoded(stream: bytes) -> list:
    return conformance.decode_frames(stream)


def _colour_references(stream: bytes) -> list:
    """The reference colours (None for a key frame) each frame's COLR is decoded against."""
    with _captured("decode_colours") as calls:
        _decoded(stream)
    return [k.get("reference") for _, k, _ in calls]


def _colour_payload(voxels: np.ndarray, colours: np.ndarray, depth: int, method: int,
                    ref_mode: int, reference: np.ndarray | None, qp: int = 0) -> bytes:
    """A COLR payload of `method` and `ref_mode` (method 1: no skipped levels) through the
    encoder's coders, for voxels in Morton order."""
    from pccodec.attributes import colour_common as cc, colour_syntax as cs
    from pccodec.attributes import neighbour_search as ns, predictive_common as pc
    from pccodec.attributes import raht_common as rc
    from pccodec.attributes import colour_encoder as ce
    order, codes = cc.decode_order(voxels, depth)
    n = len(voxels)
    if method == cs.METHOD_PREDICTIVE:
        sig = pc.rgb_to_ycocg(cc.in_decode_order(colours, order)).astype(np.int64)
        if ref_mode != cs.REF_NONE:
            sig -= pc.rgb_to_ycocg(cc.in_decode_order(reference, order))
        nb, nd = ns.find_neighbours(cc.in_decode_order(voxels, order), codes, depth)
        return (cs.write_header(method, 0, 0, ref_mode, n)
                + ce._encode_predictive(np.ascontiguousarray(sig), nb, nd, ref_mode))
    qp_c = min(qp + ce.default_chroma_qp_offset(qp), cs.MAX_QP)
    sig = rc.rgb_to_yuv_fixed(cc.in_decode_order(colours, order))
    if ref_mode != cs.REF_NONE:
        sig = sig - rc.rgb_to_yuv_fixed(cc.in_decode_order(reference, order))
    pairs, level_start = rc.raht_pairs(codes, depth)
    body, _ = ce._encode_raht(sig, codes, pairs, level_start, rc.qp_step(qp), rc.qp_step(qp_c),
                              cs.skip_array(0, 0), method)
    return cs.write_header(method, qp, qp_c, ref_mode, n) + body


def _set_colour(stream: bytes, nth: int, payload: bytes) -> bytes:
    return _payload_edit(stream, b"COLR", lambda p: payload, nth=nth, fix_index=True)


def _grid_bits_0(stream: bytes) -> bytes:
    """The stream on a grid of 0 bits: sequence header grid_bits 0, every GEOM payload the
    flags byte alone (a one-voxel grid codes nothing)."""
    head, chunks = sm.split(stream)
    chunks = [sm.patch(c, sm.SHDR, "grid_bits", 0) if c.type == b"SHDR" else
              replace(c, payload=b"\x00") if c.type == b"GEOM" else c for c in chunks]
    return sm.join(head, chunks, fix_index=True)


def _geom_trailing_bytes(stream: bytes) -> bytes:
    """Bytes after the flags byte of the zero-point frame's GEOM (frame 1), which codes
    nothing: a decoder does not read them."""
    return _payload_edit(stream, b"GEOM", lambda p: p[:1] + b"not read by any decoder", nth=1,
                         fix_index=True)


def _predicted_ref_dpcm(stream: bytes) -> bytes:
    """Frame 1's colour re-coded in method 0 with ref_mode 2 (the residual against the carried
    colours, predicted from the neighbours'): lossless, so the same frames."""
    from pccodec.attributes import colour_syntax as cs
    frames, refs = _decoded(stream), _colour_references(stream)
    f = frames[1]
    return _set_colour(stream, 1, _colour_payload(f.voxels, f.colours, f.level,
                                                  cs.METHOD_PREDICTIVE, cs.REF_DPCM, refs[1]))


def _predicted_raht_ref(stream: bytes, qp: int = 34) -> bytes:
    """Key frame 0 re-coded in colour method 1 (RAHT without skipped levels, version 1.0),
    then frame 1 in method 1 with ref_mode 1 against the colours carried from the re-coded key
    frame; labelled 1.0. The source colours are the frames the encoder's stream decodes to."""
    from pccodec.attributes import colour_syntax as cs
    frames = _decoded(stream)
    f0, f1 = frames[0], frames[1]
    s1 = _set_colour(stream, 0, _colour_payload(f0.voxels, f0.colours, f0.level, cs.METHOD_RAHT,
                                                cs.REF_NONE, None, qp))
    ref = _colour_references(s1)[1]
    s2 = _set_colour(s1, 1, _colour_payload(f1.voxels, f1.colours, f1.level, cs.METHOD_RAHT,
                                            cs.REF_DIRECT, ref, qp))
    return _relabel_minor(s2, 0)


def _key_fresh_flag(stream: bytes) -> bytes:
    """Key frame 0's GEOM sets FLAG_FRESH (bit 1) in a context-carry stream: a key frame
    starts from a fresh state anyway, so the flag changes nothing."""
    return _payload_edit(stream, b"GEOM", lambda p: bytes([p[0] | 0x02]) + p[1:])


def _block_radius_15(stream: bytes) -> bytes:
    """Every BLKM re-coded with radius 15 and its own block size and offsets: the same
    predictions, and radius 15 is the longest Exp-Golomb prefix its max_bits 5 allows a legal
    value (four 1s, then the 0)."""
    from pccodec.motion.motion_syntax import write_block_motion
    with _captured("read_block_motion") as calls:
        _decoded(stream)
    head, chunks = sm.split(stream)
    blkm = [k for k, c in enumerate(chunks) if c.type == b"BLKM"]
    assert len(blkm) == len(calls), "one read_block_motion call per BLKM chunk"
    for k, (_, _, (log2, offsets)) in zip(blkm, calls):
        if log2:
            chunks[k] = replace(chunks[k], payload=write_block_motion(offsets, log2, 15))
    return sm.join(head, chunks, fix_index=True)


def _positions_frames():
    clouds, _ = body_sequence(2)
    return clouds, {"voxel_size": 0.7, "intra_only": True}


FEATURES += [
    Feature("grid-bits-0", "Two key frames of one point each, geometry only, on a grid of 0 "
            "bits (a single voxel): the sequence header says grid_bits 0 and each GEOM payload "
            "is its flags byte alone.", lambda: (_single_point_zero_grid()[0] * 2,
                                                 {"voxel_size": 1.0, "intra_only": True}),
            post=_grid_bits_0, same_frames=False),
    Feature("zero-point-geom-trailing-bytes", "Three frames, the middle one a predicted frame "
            "of zero points whose GEOM payload has 23 bytes after its flags byte: a payload "
            "that codes nothing is not read past its flags byte, so they are ignored.",
            lambda: (_with_empty()[0], {**_with_empty()[1], **OLD_TOOLS, "gop_threshold": 1.0}),
            post=_geom_trailing_bytes),
    Feature("predicted-colour-ref-dpcm", "A key frame and a predicted frame with skeleton "
            "motion whose lossless colour (method 0) uses ref_mode 2: the residual against the "
            "carried colours, predicted from the neighbours' residuals.",
            lambda: _seq(2, n=800, voxel_size=1.0, gop_threshold=1.0, **OLD_TOOLS),
            post=_predicted_ref_dpcm),
    Feature("predicted-colour-raht-ref", "A key frame in colour method 1 (RAHT, qp 34) and a "
            "predicted frame in method 1 with ref_mode 1 (RAHT of the difference to the carried "
            "colours).", lambda: _seq(2, n=800, voxel_size=1.0, gop_threshold=1.0,
                                      colour="lossy", colour_qp=34, **OLD_TOOLS),
            post=_predicted_raht_ref, same_frames=False),
    Feature("lod-positions", "Two key frames on voxel size 0.7 decoded at level of detail 3; "
            "the description also records the MD5 of the nodes' input-space positions (the "
            "centres of their cubes, conformance/README.md).", _positions_frames,
            {"max_depth": 3, "frames": None}, positions=True),
    Feature("block-motion-radius-15", "The sliding-half frames with block motion, every BLKM "
            "re-coded with radius 15: the longest legal Exp-Golomb prefix of its field (four "
            "1s under max_bits 5), same predictions.",
            lambda: _sliding_half(context_carry=False, motion_steps=False),
            post=_block_radius_15, version="1.3"),
    Feature("key-fresh-flag", "A GOP of three frames with context carry whose key frame's GEOM "
            "sets the fresh flag: a key frame starts from a fresh state anyway, so nothing "
            "changes.", lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0, block_motion=False,
                                     motion_steps=False),
            post=_key_fresh_flag, version="1.5"),
    Feature("predicted-interleaved-random-access-even", "One GOP of eight interleaved frames "
            "decoded by random access from frame 6: its chain 4, 2 and the key frame are "
            "decoded, and the MOTN chunks of frames 1, 3 and 5, which it skips, are still read "
            "(bone motion is differential in stream order); frame 7 then needs frame 5.",
            lambda: _seq(8, voxel_size=1.0, gop_threshold=1.0, max_gop=8,
                         reference="interleaved"), {"max_depth": None, "frames": [6, 8]},
            version="1.6"),
    Feature("predicted-colour-inter", "A key frame and a predicted frame with skeleton motion "
            "and lossy colour (colour_qp 28) whose predicted frame's colour uses ref_mode 3: "
            "inter RAHT, each level's prediction blended with the carried colours' RAHT "
            "coefficients by a coded weight (colour-coding.md §6.7).",
            lambda: _seq(2, n=800, voxel_size=1.0, gop_threshold=1.0, colour="lossy",
                         colour_qp=28), version="1.7"),
]


# The fast-decoding profile (TOOL_FAST_CODING, docs/fast-profile.md).
VERSION_V18 = "1.8"
BASE_STREAM_V18 = "fast-predicted-lossy"
FEATURES += [
    Feature("fast-intra-lossless", "Two key frames in the fast profile, lossless colour: "
            "level-sliced octree and Morton Haar with every step 1.",
            lambda: _seq(2, voxel_size=1.0, intra_only=True, profile="fast"), version="1.8"),
    Feature(BASE_STREAM_V18, "A GOP of three frames in the fast profile with skeleton and "
            "block motion, colour qp 34: predicted occupancy in the geometry contexts, colour "
            "coded against the carried colours where smaller.",
            lambda: _seq(3, voxel_size=1.0, gop_threshold=1.0, colour="lossy", colour_qp=34,
                         profile="fast"), same_frames=False, version="1.8"),
    Feature("fast-geometry-previous", "Four geometry-only frames in the fast profile, each "
            "predicted from the frame before.",
            lambda: (geometry_only(_seq(4, voxel_size=1.0)[0]),
                     {**_seq(4, voxel_size=1.0)[1], "gop_threshold": 1.0,
                      "reference": "previous", "profile": "fast"}), version="1.8"),
    Feature("fast-lod", "Two key frames in the fast profile decoded at level of detail 3: only "
            "the level data of levels 0-2 is read.",
            lambda: (_positions_frames()[0], {**_positions_frames()[1], "profile": "fast"}),
            {"max_depth": 3, "frames": None}, positions=True, version="1.8"),
]


def _fast_level_sizes(p: bytes, edit: Callable[[list], list], depth: int) -> bytes:
    """A fast GEOM payload with its level table (depth u32) edited; the data as it was."""
    sizes = list(struct.unpack_from(f"<{depth}I", p, 0))
    return struct.pack(f"<{depth}I", *edit(sizes)) + p[4 * depth:]


def _fast_cut_last_level(p: bytes, depth: int) -> bytes:
    sizes = list(struct.unpack_from(f"<{depth}I", p, 0))
    cut = sizes[-1] // 2
    sizes[-1] -= cut
    return struct.pack(f"<{depth}I", *sizes) + p[4 * depth:len(p) - cut]


def invalid_streams_v18(fast: bytes) -> list[tuple[str, str, str, Callable[[], bytes]]]:
    """(name, error class, description, () -> stream) of the invalid 1.8 streams; `fast` is
    the fast-profile GOP of three frames."""
    depth = _shdr(fast)[12]
    return [
        ("fast-tool-in-v1.6", "CorruptStreamError", "the stream is labelled version 1.6 but "
         "its sequence header sets TOOL_FAST_CODING, which version 1.8 added",
         lambda: _relabel_minor(fast, 6)),
        ("fast-with-context-carry", "CorruptStreamError", "TOOL_FAST_CODING with "
         "TOOL_CONTEXT_CARRY (the fast profile carries nothing between frames)",
         lambda: _patched(fast, b"SHDR", sm.SHDR, "tools",
                          _tools(fast) | ids.TOOL_CONTEXT_CARRY)),
        ("fast-level-size-past-payload", "CorruptStreamError", "key frame 0's GEOM level "
         "table says one byte more for its last level than the payload holds",
         lambda: _payload_edit(fast, b"GEOM", lambda p: _fast_level_sizes(
             p, lambda s: s[:-1] + [s[-1] + 1], depth))),
        ("fast-level-cut", "CorruptStreamError", "key frame 0's GEOM last level cut to half, "
         "its size in the table with it (the range decoder runs out of bytes)",
         lambda: _payload_edit(fast, b"GEOM", lambda p: _fast_cut_last_level(p, depth),
                               fix_index=True)),
        ("fast-too-many-nodes", "CorruptStreamError", "key frame 0's frame header announces "
         "half its points: a level of its octree holds more nodes than that",
         lambda: _patched_count(fast, -(struct.unpack_from("<I", _fhdr0(fast), 12)[0] // 2))),
        ("fast-colr-levels", "CorruptStreamError", "key frame 0's COLR says one Haar level "
         "more than its points need", lambda: _payload_edit(
             fast, b"COLR", lambda p: p[:1] + bytes([p[1] + 1]) + p[2:])),
        ("fast-colr-ref-mode-2", "CorruptStreamError", "key frame 0's COLR says ref_mode 2 "
         "(only 0 and 1 exist)", lambda: _payload_edit(fast, b"COLR",
                                                       lambda p: bytes([2]) + p[1:])),
        ("fast-colr-ref-on-key-frame", "CorruptStreamError", "key frame 0's COLR says ref_mode "
         "1, but a key frame has no reference colours", lambda: _payload_edit(
             fast, b"COLR", lambda p: bytes([1]) + p[1:])),
        ("fast-colr-cut", "CorruptStreamError", "key frame 0's COLR cut to its header and "
         "four bytes of body (CRC and index updated)", lambda: _payload_edit(
             fast, b"COLR", lambda p: p[:2 + 4 * p[1] + 6 + 4], fix_index=True)),
    ]


def _fhdr0(data: bytes) -> bytes:
    _, chunks = sm.split(data)
    return chunks[sm.find(chunks, b"FHDR")].payload


def encode_feature(feature: Feature) -> bytes:
    frames, kw = feature.make()
    kw = {k: v for k, v in kw.items() if v is not None}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.spc"
        pccodec.encode(frames, path, **kw)
        data = path.read_bytes()
    return feature.post(data) if feature.post else data


def describe_valid(feature: Feature, data: bytes) -> dict:
    dec = feature.decode
    frames = conformance.decode_frames(data, dec["max_depth"], dec["frames"])
    with pccodec.open(data) as r:
        header = r.header
        types = [r.frame_info(i)["type"] for i in range(len(r))] if r.index else []
    return {"description": feature.description, "version": feature.version,
            "stream": {"frame_count": header.frame_count, "grid_bits": header.grid_bits,
                       "tools": header.tools, "frame_types": types, "bytes": len(data)},
            "decode": dec, "frames": [conformance.frame_record(f, feature.positions)
                                      for f in frames]}


def write_pair(spc: Path, data: bytes, desc: dict, force: bool) -> str:
    if spc.exists() and not force:
        return "kept (frozen)"
    spc.parent.mkdir(parents=True, exist_ok=True)
    spc.write_bytes(data)
    spc.with_suffix(".json").write_text(json.dumps(desc, indent=2) + "\n", encoding="utf-8")
    return "written"


# --- the invalid streams ------------------------------------------------------------------
def _patched(data: bytes, ctype: bytes, table: dict, name: str, value, nth: int = 0) -> bytes:
    head, chunks = sm.split(data)
    k = sm.find(chunks, ctype, nth)
    chunks[k] = sm.patch(chunks[k], table, name, value)
    return sm.join(head, chunks)


def _chunk_offset(data: bytes, ctype: bytes, nth: int = 0) -> int:
    head, chunks = sm.split(data)
    return sm.offsets(head, chunks)[sm.find(chunks, ctype, nth)]


def _payload_edit(data: bytes, ctype: bytes, edit: Callable[[bytes], bytes], nth: int = 0,
                  fix_index: bool = False) -> bytes:
    head, chunks = sm.split(data)
    k = sm.find(chunks, ctype, nth)
    chunks[k] = replace(chunks[k], payload=edit(chunks[k].payload))
    return sm.join(head, chunks, fix_index=fix_index)


def _chunks_edit(data: bytes, edit: Callable[[list], list], fix_index: bool = True) -> bytes:
    head, chunks = sm.split(data)
    return sm.join(head, edit(chunks), fix_index=fix_index)


def _flip(b: bytes, at: int, mask: int = 0x01) -> bytes:
    out = bytearray(b)
    out[at] ^= mask
    return bytes(out)


def _swap_geom_colr(chunks):
    g, c = sm.find(chunks, b"GEOM"), sm.find(chunks, b"COLR")
    chunks[g], chunks[c] = chunks[c], chunks[g]
    return chunks


def _drop(ctype: bytes, nth: int = 0):
    def edit(chunks):
        del chunks[sm.find(chunks, ctype, nth)]
        return chunks
    return edit


def _insert_before(ctype: bytes, new: sm.RawChunk, nth: int = 0):
    def edit(chunks):
        chunks.insert(sm.find(chunks, ctype, nth), new)
        return chunks
    return edit


def _lying_length(data: bytes, ctype: bytes, length: int, nth: int = 0) -> bytes:
    at = _chunk_offset(data, ctype, nth)
    return data[:at + 4] + struct.pack("<I", length) + data[at + 8:]


def _index_entry_edit(field_off: int, fmt: str, value, entry: int = 1):
    def edit(p: bytes) -> bytes:
        return sm.set_field(p, 4 + sm.ENTRY_SIZE * entry + field_off, fmt, value)
    return edit


# The base stream of each invalid stream, when it is not BASE_STREAM.
BASE_STREAM = "predicted-short"
OTHER_BASES = {"num-points-over-grid": "geometry-lossless", "num-points-max": "max-grid",
               "num-points-over-limit": "max-grid", "geom-zero-bomb": "max-grid",
               "geom-zero-bomb-in-budget": "max-grid",
               "predicted-frame-without-tool": "predicted-no-motion"}


def invalid_streams(base: bytes, intra: bytes, maxg: bytes, nomo: bytes
                    ) -> list[tuple[str, str, str, Callable[[], bytes]]]:
    """(name, error class, description, () -> stream) for every invalid stream; `base` has
    colour, skeleton motion and predicted frames, `intra` is geometry-only key frames, `maxg`
    the 21-bit grid, `nomo` predicted frames without motion."""
    S, F = sm.SHDR, sm.FHDR
    fidx = _chunk_offset(base, b"FIDX")
    geom1 = _chunk_offset(base, b"GEOM", 1)
    out = [
        ("empty-file", "NotSpcError", "a zero-byte file", lambda: b""),
        ("wrong-magic", "NotSpcError", "the magic's 'S' changed to 's'",
         lambda: base[:1] + b"s" + base[2:]),
        ("text-file", "NotSpcError", "a PLY text header instead of a .spc stream",
         lambda: b"ply\nformat ascii 1.0\nelement vertex 1\nend_header\n0 0 0\n"),
        ("version-2", "UnsupportedVersionError", "file header says major version 2",
         lambda: base[:8] + b"\x02" + base[9:]),
        ("file-header-reserved", "CorruptStreamError", "file header reserved u16 = 1",
         lambda: base[:10] + b"\x01\x00" + base[12:]),
        ("truncated-file-header", "TruncatedStreamError", "only the first 10 bytes (magic + "
         "major + minor)", lambda: base[:10]),
        ("truncated-chunk-header", "TruncatedStreamError", "cut 5 bytes into the second "
         "frame's GEOM chunk header", lambda: base[:geom1 + 5]),
        ("truncated-payload", "TruncatedStreamError", "cut in the middle of the second frame's "
         "GEOM payload", lambda: base[:geom1 + 8 + 10]),
        ("truncated-shdr", "TruncatedStreamError", "cut inside the sequence header payload",
         lambda: base[:12 + 8 + 20]),
        ("truncated-crc", "TruncatedStreamError", "cut inside the CRC of the first frame's GEOM",
         lambda: base[:_chunk_offset(base, b"COLR") - 2]),
        ("truncated-after-frame", "TruncatedStreamError", "cut after the first frame's last "
         "chunk: later frames missing", lambda: base[:_chunk_offset(base, b"FHDR", 1)]),
        ("truncated-index", "TruncatedStreamError", "cut inside the frame index (FIDX) payload",
         lambda: base[:fidx + 8 + 9]),
        ("truncated-end", "TruncatedStreamError", "cut inside the SEND chunk", lambda: base[:-6]),
        ("bad-crc", "CorruptStreamError", "the first GEOM chunk's CRC changed",
         lambda: _flip(base, _chunk_offset(base, b"COLR") - 1)),
        ("bad-crc-payload", "CorruptStreamError", "a byte of the first GEOM payload changed, "
         "CRC not updated", lambda: _flip(base, _chunk_offset(base, b"GEOM") + 8 + 3, 0x40)),
        ("bad-chunk-type", "CorruptStreamError", "a chunk type with a non-letter byte (G3OM)",
         lambda: _chunks_edit(base, lambda cs: [replace(c, type=b"G3OM") if c.type == b"GEOM" else c
                                        for c in cs], fix_index=False)),
        ("unknown-critical-chunk", "CorruptStreamError", "an unknown critical chunk ZZZZ "
         "(valid CRC) inside the first frame",
         lambda: _chunks_edit(base, _insert_before(b"GEOM", sm.RawChunk(b"ZZZZ", b"must stop")))),
        ("missing-shdr", "CorruptStreamError", "no sequence header: the first chunk is a FHDR",
         lambda: _chunks_edit(base, _drop(b"SHDR"), fix_index=True)),
        ("duplicate-shdr", "CorruptStreamError", "a second SHDR before the first frame",
         lambda: _chunks_edit(base, lambda cs: cs[:1] + [cs[0]] + cs[1:])),
        ("layout-colr-before-geom", "CorruptStreamError", "COLR before GEOM in the first frame",
         lambda: _chunks_edit(base, _swap_geom_colr)),
        ("layout-missing-geom", "CorruptStreamError", "the first frame has no GEOM chunk",
         lambda: _chunks_edit(base, _drop(b"GEOM"))),
        ("shdr-reserved", "CorruptStreamError", "sequence header reserved byte = 1",
         lambda: _patched(base, b"SHDR", S, "reserved", 1)),
        ("shdr-unknown-tool", "CorruptStreamError", "sequence header tools bit 7 set",
         lambda: _patched(base, b"SHDR", S, "tools", 0x87)),
        ("shdr-trailing-bytes", "CorruptStreamError", "a 53-byte sequence header (the 52 "
         "bytes and a zero byte)",
         lambda: _payload_edit(base, b"SHDR", lambda p: p + b"\0", fix_index=True)),
        ("fhdr-reserved", "CorruptStreamError", "frame header reserved u8 = 1 (frame 1)",
         lambda: _patched(base, b"FHDR", F, "reserved8", 1, nth=1)),
        ("fhdr-reserved16", "CorruptStreamError", "frame header reserved u16 = 0x8000 (frame 0)",
         lambda: _patched(base, b"FHDR", F, "reserved16", 0x8000)),
        ("geom-reserved-flags", "CorruptStreamError", "geometry payload header byte with "
         "reserved bits set",
         lambda: _payload_edit(base, b"GEOM", lambda p: bytes([p[0] | 0x80]) + p[1:])),
        ("colour-format-2", "CorruptStreamError", "colour_format 2 (undefined)",
         lambda: _patched(base, b"SHDR", S, "colour_format", 2)),
        ("skeleton-model-9", "CorruptStreamError", "skeleton_model 9 (undefined)",
         lambda: _patched(base, b"SHDR", S, "skeleton_model", 9)),
        ("fps-den-zero", "CorruptStreamError", "frame rate denominator 0",
         lambda: _patched(base, b"SHDR", S, "fps_den", 0)),
        ("voxel-size-nan", "CorruptStreamError", "voxel_size NaN",
         lambda: _patched(base, b"SHDR", S, "voxel_size", float("nan"))),
        ("voxel-size-zero", "CorruptStreamError", "voxel_size 0",
         lambda: _patched(base, b"SHDR", S, "voxel_size", 0.0)),
        ("origin-infinite", "CorruptStreamError", "origin_x infinite",
         lambda: _patched(base, b"SHDR", S, "origin_x", float("inf"))),
        ("tools-colour-mismatch", "CorruptStreamError", "tools bit 0 (colour) clear while "
         "colour_format is 1", lambda: _patched(base, b"SHDR", S, "tools",
                                               _tools(base) & ~1)),
        ("tools-skeleton-mismatch", "CorruptStreamError", "skeleton_model 0 while tools bit 2 "
         "(skeleton motion) is set", lambda: _patched(base, b"SHDR", S, "skeleton_model", 0)),
        ("predicted-frame-without-tool", "CorruptStreamError", "tools bit 1 (predicted frames) "
         "clear, but frame 1 is a predicted frame",
         lambda: _patched(nomo, b"SHDR", S, "tools", _tools(nomo) & ~2)),
        ("grid-bits-22", "LimitExceededError", "grid_bits 22, above the format's 21",
         lambda: _patched(base, b"SHDR", S, "grid_bits", 22)),
        ("frame-count-billions", "LimitExceededError", "frame_count 4 000 000 000",
         lambda: _patched(base, b"SHDR", S, "frame_count", 4_000_000_000)),
        ("frame-count-mismatch", "CorruptStreamError", "frame_count one more than the frames "
         "and index entries present", lambda: _patched(base, b"SHDR", S, "frame_count",
                                                       _frame_count(base) + 1)),
        ("frame-type-2", "CorruptStreamError", "frame_type 2 (undefined) in frame 1",
         lambda: _patched(base, b"FHDR", F, "frame_type", 2, nth=1)),
        ("frame-index-wrong", "CorruptStreamError", "frame 1's header says frame_index 7",
         lambda: _patched(base, b"FHDR", F, "frame_index", 7, nth=1)),
        ("key-ref-not-self", "CorruptStreamError", "a key frame whose ref_index is not itself",
         lambda: _patched(base, b"FHDR", F, "ref_index", 1, nth=0)),
        ("predicted-ref-forward", "CorruptStreamError", "predicted frame 1 refers to frame 2",
         lambda: _patched(base, b"FHDR", F, "ref_index", 2, nth=1)),
        ("num-points-billions", "LimitExceededError", "frame 0 claims 4 000 000 000 points",
         lambda: _patched(base, b"FHDR", F, "num_points", 4_000_000_000)),
        ("num-points-max", "LimitExceededError", f"a 21-bit grid, frame 0 claims {MAXP} points "
         "(the format's maximum) with a payload of a few kilobytes: beyond its point budget",
         lambda: _patched(maxg, b"FHDR", F, "num_points", MAXP)),
        ("num-points-over-limit", "LimitExceededError", f"a 21-bit grid, frame 0 claims {MAXP + 1} "
         "points, one above the format's maximum",
         lambda: _patched(maxg, b"FHDR", F, "num_points", MAXP + 1)),
        ("geom-zero-bomb", "LimitExceededError", f"a 21-bit grid, frame 0 claims {MAXP} points "
         "and its GEOM payload is 1000 zero bytes, which would decode as ever more occupied "
         "nodes: more points than the point budget of 1000 bytes allows",
         lambda: _payload_edit(_patched(maxg, b"FHDR", F, "num_points", MAXP), b"GEOM",
                               lambda p: bytes(1001), fix_index=True)),
        ("geom-zero-bomb-in-budget", "CorruptStreamError", "a 21-bit grid, frame 0 claims "
         "exactly the point budget of its 300-byte GEOM payload of zeros, which decode as ever "
         "more occupied nodes until the payload runs out",
         lambda: _payload_edit(_patched(maxg, b"FHDR", F, "num_points",
                                        point_budget(300)), b"GEOM",
                               lambda p: bytes(300), fix_index=True)),
        ("num-points-plus-one", "CorruptStreamError", "frame 0 claims one point more than its "
         "geometry holds", lambda: _patched_count(base, +1)),
        ("num-points-over-grid", "CorruptStreamError", "a 1-bit grid (8 voxels) and a frame "
         "claiming 9 points", lambda: _patched(_patched(intra, b"SHDR", S, "grid_bits", 1),
                                       b"FHDR", F, "num_points", 9)),
        ("chunk-length-huge", "LimitExceededError", "a GEOM chunk length of 0xFFFFFFF0, above "
         "the 2^30 limit", lambda: _lying_length(base, b"GEOM", 0xFFFFFFF0)),
        ("chunk-length-past-end", "TruncatedStreamError", "a GEOM chunk length of 2^30 (the "
         "limit) in a small file", lambda: _lying_length(base, b"GEOM", 1 << 30)),
        ("chunk-length-short", "CorruptStreamError", "a GEOM chunk length 4 bytes short: the "
         "CRC is read from the payload",
         lambda: _lying_length(base, b"GEOM", _payload_len(base, b"GEOM") - 4)),
        ("geom-payload-cut", "CorruptStreamError", "the first GEOM payload cut to 6 bytes (CRC "
         "and index updated)",
         lambda: _payload_edit(base, b"GEOM", lambda p: p[:6], fix_index=True)),
        ("geom-payload-empty", "CorruptStreamError", "an empty GEOM payload (CRC and index "
         "updated)", lambda: _payload_edit(base, b"GEOM", lambda p: b"", fix_index=True)),
        ("colr-payload-cut", "CorruptStreamError", "the first COLR payload cut to its 8-byte "
         "header (CRC and index updated)", lambda: _payload_edit(base, b"COLR", lambda p: p[:8],
                                                         fix_index=True)),
        ("skel-payload-empty", "CorruptStreamError", "an empty SKEL payload",
         lambda: _payload_edit(base, b"SKEL", lambda p: b"", fix_index=True)),
        ("motn-payload-garbage", "CorruptStreamError", "a MOTN payload of 0xFF bytes",
         lambda: _payload_edit(base, b"MOTN", lambda p: b"\xff" * len(p))),
        ("index-count-mismatch", "CorruptStreamError", "FIDX entry_count one less than frames",
         lambda: _payload_edit(base, b"FIDX", lambda p: sm.set_field(p, 0, "I",
                                                             struct.unpack_from("<I", p)[0] - 1)
                       [:-sm.ENTRY_SIZE])),
        ("index-offset-wrong", "CorruptStreamError", "FIDX entry 1 points 3 bytes into its "
         "frame header", lambda: _payload_edit(base, b"FIDX", _index_entry_edit(
             0, "Q", _chunk_offset(base, b"FHDR", 1) + 3))),
        ("index-offset-past-end", "CorruptStreamError", "FIDX entry 1 points past the end",
         lambda: _payload_edit(base, b"FIDX", _index_entry_edit(0, "Q", 1 << 40))),
        ("index-size-wrong", "CorruptStreamError", "FIDX entry 1's size one byte short",
         lambda: _payload_edit(base, b"FIDX", _index_entry_edit(
             8, "I", _index_size(base, 1) - 1))),
        ("index-type-wrong", "CorruptStreamError", "FIDX entry 1 says key frame, the frame is "
         "predicted", lambda: _payload_edit(base, b"FIDX", _index_entry_edit(12, "B", 0))),
        ("end-points-outside", "CorruptStreamError", "SEND index_offset past the end",
         lambda: _payload_edit(base, b"SEND", lambda p: struct.pack("<Q", 1 << 33))),
        ("end-points-elsewhere", "CorruptStreamError", "SEND index_offset at the first frame "
         "header instead of FIDX",
         lambda: _payload_edit(base, b"SEND",
                               lambda p: struct.pack("<Q", _chunk_offset(base, b"FHDR")))),
        ("trailing-garbage", "CorruptStreamError", "16 bytes of garbage after SEND",
         lambda: base + b"GARBAGE-GARBAGE!"),
    ]
    return out


# Invalid streams of version 1.1, from its base stream.
BASE_STREAM_V11 = "colour-lossy-lod"
VERSION_V11 = "1.1"


def _colr_field(p: bytes, at: int, value: int) -> bytes:
    return p[:at] + bytes([value]) + p[at + 1:]


def invalid_streams_v11(lod: bytes) -> list[tuple[str, str, str, Callable[[], bytes]]]:
    """(name, error class, description, () -> stream) of the invalid 1.1 streams; `lod` has
    lossy colour in method 2 on a grid of `grid_bits` bits."""
    top = 3 * struct.unpack_from("<B", _shdr(lod), sm.SHDR["grid_bits"][0])[0]
    return [
        ("colr-lod-skip-luma-over-tree", "CorruptStreamError", f"the first COLR payload's "
         f"skip_luma is {top + 1}, one more than the RAHT tree's levels",
         lambda: _payload_edit(lod, b"COLR", lambda p: _colr_field(p, 10, top + 1))),
        ("colr-lod-skip-chroma-over-tree", "CorruptStreamError", "the first COLR payload's "
         "skip_chroma is 255", lambda: _payload_edit(lod, b"COLR", lambda p: _colr_field(p, 11,
                                                                                       255))),
        ("colr-lod-fields-cut", "CorruptStreamError", "the first COLR payload cut inside its "
         "level fields (11 bytes; CRC and index updated)",
         lambda: _payload_edit(lod, b"COLR", lambda p: p[:11], fix_index=True)),
        ("colr-method-3", "CorruptStreamError", "the first COLR payload says colour method 3 "
         "(undefined)", lambda: _payload_edit(lod, b"COLR", lambda p: _colr_field(p, 1, 3))),
    ]


# Invalid streams of version 1.2, from its base stream.
BASE_STREAM_V12 = "colour-lossy-mix"
VERSION_V12 = "1.2"


def _relabel_minor(stream: bytes, minor: int) -> bytes:
    head, chunks = sm.split(stream)
    return sm.join(head[:9] + bytes([minor]) + head[10:], chunks)


def invalid_streams_v12(mix: bytes) -> list[tuple[str, str, str, Callable[[], bytes]]]:
    """(name, error class, description, () -> stream) of the invalid 1.2 streams; `mix` has
    lossy colour in method 3."""
    return [
        ("colr-method-3-in-v1.1", "CorruptStreamError", "the stream is labelled version 1.1 but "
         "its COLR payloads use colour method 3, which version 1.2 added",
         lambda: _relabel_minor(mix, 1)),
        ("colr-method-4", "CorruptStreamError", "the first COLR payload says colour method 4 "
         "(undefined)", lambda: _payload_edit(mix, b"COLR", lambda p: _colr_field(p, 1, 4))),
        ("colr-mix-body-cut", "CorruptStreamError", "the first COLR payload of method 3 cut to "
         "its first 40 bytes (CRC and index updated)",
         lambda: _payload_edit(mix, b"COLR", lambda p: p[:40], fix_index=True)),
    ]


# Invalid streams of version 1.3, from its base stream.
BASE_STREAM_V13 = "predicted-block-motion"
VERSION_V13 = "1.3"


def _forged_blkm(log2: int, radius: int, offsets: list) -> bytes:
    from pccodec.motion import motion_syntax as ms
    w = ms._Writer(ms.BLOCK_GROUPS)
    w.uint(ms.BLOCK_GROUP_PARAM, log2)
    w.uint(ms.BLOCK_GROUP_PARAM, radius)
    for o in offsets:
        for a in range(3):
            w.sint(ms.BLOCK_GROUP_OFFSET[a], o[a])
    return w.finish()


def invalid_streams_v13(blk: bytes) -> list[tuple[str, str, str, Callable[[], bytes]]]:
    """(name, error class, description, () -> stream) of the invalid 1.3 streams; `blk` has
    block motion with offsets in its first BLKM chunk."""
    return [
        ("blkm-tool-in-v1.2", "CorruptStreamError", "the stream is labelled version 1.2 but its "
         "sequence header sets TOOL_BLOCK_MOTION, which version 1.3 added",
         lambda: _relabel_minor(blk, 2)),
        ("blkm-offset-beyond-radius", "CorruptStreamError", "the first BLKM payload says radius "
         "1 and then codes an offset of 2", lambda: _payload_edit(
             blk, b"BLKM", lambda p: _forged_blkm(4, 1, [(2, 0, 0)]), fix_index=True)),
        ("blkm-block-log2-9", "CorruptStreamError", "the first BLKM payload says blocks of "
         "2^9 voxels (the limit is 2^8)", lambda: _payload_edit(
             blk, b"BLKM", lambda p: _forged_blkm(9, 1, []), fix_index=True)),
        ("blkm-cut", "CorruptStreamError", "the first BLKM payload cut to half its length "
         "(CRC and index updated)",
         lambda: _payload_edit(blk, b"BLKM", lambda p: p[:len(p) // 2], fix_index=True)),
        ("blkm-missing", "CorruptStreamError", "the first predicted frame has no BLKM chunk "
         "although the sequence header sets TOOL_BLOCK_MOTION",
         lambda: _chunks_edit(blk, lambda c: c[:sm.find(c, b"BLKM")] + c[sm.find(c, b"BLKM") + 1:])),
    ]


# Invalid streams of version 1.4, from its base stream.
BASE_STREAM_V14 = "predicted-previous"
VERSION_V14 = "1.4"


def invalid_streams_v14(prev: bytes, nomo: bytes
                        ) -> list[tuple[str, str, str, Callable[[], bytes]]]:
    """(name, error class, description, () -> stream) of the invalid 1.4 streams; `prev` is one
    GOP of four frames, each predicted from the frame before, `nomo` the same without motion
    (so without SKEL chunks in its predicted frames)."""
    return [
        ("prev-ref-tool-in-v1.3", "CorruptStreamError", "the stream is labelled version 1.3 but "
         "its sequence header sets TOOL_PREVIOUS_REFERENCE, which version 1.4 added",
         lambda: _relabel_minor(prev, 3)),
        ("prev-ref-without-tool", "CorruptStreamError", "TOOL_PREVIOUS_REFERENCE cleared in the "
         "sequence header: frame 2 then refers to frame 1, which is not its key frame",
         lambda: _patched(nomo, b"SHDR", sm.SHDR, "tools",
                          _tools(nomo) & ~ids.TOOL_PREVIOUS_REFERENCE)),
        ("prev-ref-skips-a-frame", "CorruptStreamError", "frame 3 refers to frame 1, which is "
         "neither its key frame nor the frame before it",
         lambda: _patched(prev, b"FHDR", sm.FHDR, "ref_index", 1, nth=3)),
        ("prev-ref-self", "CorruptStreamError", "frame 2 refers to itself",
         lambda: _patched(prev, b"FHDR", sm.FHDR, "ref_index", 2, nth=2)),
    ]


# Invalid streams of version 1.5, from its base stream.
BASE_STREAM_V15 = "predicted-context-carry"
VERSION_V15 = "1.5"


def invalid_streams_v15(carry: bytes, intra: bytes, intra_pred: bytes
                        ) -> list[tuple[str, str, str, Callable[[], bytes]]]:
    """(name, error class, description, () -> stream) of the invalid 1.5 streams; `carry` is
    a GOP of three frames with context carry, `intra` a stream of key frames only,
    `intra_pred` a GOP of predicted frames without context carry."""
    return [
        ("context-carry-tool-in-v1.4", "CorruptStreamError", "the stream is labelled version "
         "1.4 but its sequence header sets TOOL_CONTEXT_CARRY, which version 1.5 added",
         lambda: _relabel_minor(carry, 4)),
        ("context-carry-without-predicted-frames", "CorruptStreamError", "TOOL_CONTEXT_CARRY "
         "set in a version 1.5 stream whose sequence header has no TOOL_PREDICTED_FRAMES",
         lambda: _relabel_minor(_patched(intra, b"SHDR", sm.SHDR, "tools",
                                         _tools(intra) | ids.TOOL_CONTEXT_CARRY), 5)),
        ("geom-fresh-without-carry", "CorruptStreamError", "frame 1's geometry payload sets "
         "FLAG_FRESH (bit 1) in a version 1.5 stream without TOOL_CONTEXT_CARRY, where no "
         "coder state is carried to start afresh from",
         lambda: _payload_edit(_relabel_minor(intra_pred, 5), b"GEOM",
                               lambda p: bytes([p[0] | 0x02]) + p[1:], nth=1)),
        ("context-carry-cleared", "CorruptStreamError", "TOOL_CONTEXT_CARRY cleared in the "
         "sequence header: the predicted geometry payloads then decode from a fresh coder "
         "state, which is not the one they were coded from",
         lambda: _patched(carry, b"SHDR", sm.SHDR, "tools",
                          _tools(carry) & ~ids.TOOL_CONTEXT_CARRY)),
    ]


# Invalid streams of version 1.6, from its base stream.
BASE_STREAM_V16 = "predicted-motion-steps"
VERSION_V16 = "1.6"


def _forged_motn(steps: tuple[int, int], bone0: dict[int, int]) -> bytes:
    """A bone_motion() payload on steps: the two shifts, then bone 0's fields from `bone0`
    (field -> coded value; w is field 0, its residual) and 0 for every other field, in the
    syntax's order x, y, z, w, tx, ty, tz."""
    from pccodec.motion import motion_syntax as ms
    w = ms._Writer(ms.MOTION_STEPS_GROUPS)
    for s in steps:
        w.uint(ms.MOTION_GROUP_STEPS, s)
    for b in range(20):
        for f in (1, 2, 3, 0, 4, 5, 6):
            w.sint(f, bone0.get(f, 0) if b == 0 else 0)
    return w.finish()


def invalid_streams_v16(steps: bytes, nomo: bytes, inter: bytes
                        ) -> list[tuple[str, str, str, Callable[[], bytes]]]:
    """(name, error class, description, () -> stream) of the invalid 1.6 streams; `steps` is a
    GOP of three frames with motion on steps, `nomo` predicted frames without motion, `inter`
    a GOP of six interleaved frames."""
    from pccodec.motion.skinning_common import QUAT_ONE
    return [
        ("motion-steps-tool-in-v1.5", "CorruptStreamError", "the stream is labelled version "
         "1.5 but its sequence header sets TOOL_MOTION_STEPS, which version 1.6 added",
         lambda: _relabel_minor(steps, 5)),
        ("motion-steps-without-skeleton-motion", "CorruptStreamError", "TOOL_MOTION_STEPS set "
         "in a version 1.6 stream whose predicted frames carry no skeleton motion",
         lambda: _relabel_minor(_patched(nomo, b"SHDR", sm.SHDR, "tools",
                                         _tools(nomo) | ids.TOOL_MOTION_STEPS), 6)),
        ("motion-steps-shift-11", "CorruptStreamError", "the first MOTN payload says a "
         "rotation step of 2^11 (the limit is 2^10)", lambda: _payload_edit(
             steps, b"MOTN", lambda p: _forged_motn((11, 0), {}), fix_index=True)),
        ("motion-steps-quaternion-beyond-one", "CorruptStreamError", "the first MOTN payload "
         "codes x = (QUAT_ONE / 16 + 1) steps of 16 for bone 0, beyond QUAT_ONE",
         lambda: _payload_edit(steps, b"MOTN", lambda p: _forged_motn(
             (4, 0), {1: QUAT_ONE // 16 + 1}), fix_index=True)),
        ("motion-steps-negative-w", "CorruptStreamError", "the first MOTN payload codes bone "
         "0 with x = y = z = 0 and a w residual of -QUAT_ONE - 1, so w < 0",
         lambda: _payload_edit(steps, b"MOTN", lambda p: _forged_motn(
             (0, 0), {0: -QUAT_ONE - 1}), fix_index=True)),
        ("motion-steps-cut", "CorruptStreamError", "the first MOTN payload cut to half its "
         "length (CRC and index updated)",
         lambda: _payload_edit(steps, b"MOTN", lambda p: p[:len(p) // 2], fix_index=True)),
        ("interleaved-tool-in-v1.5", "CorruptStreamError", "the stream is labelled version "
         "1.5 but its sequence header sets TOOL_INTERLEAVED_REFERENCE, which version 1.6 added",
         lambda: _relabel_minor(_patched(inter, b"SHDR", sm.SHDR, "tools",
                                         _tools(inter) & ~ids.TOOL_MOTION_STEPS), 5)),
        ("interleaved-without-previous-reference", "CorruptStreamError",
         "TOOL_INTERLEAVED_REFERENCE set without TOOL_PREVIOUS_REFERENCE",
         lambda: _patched(inter, b"SHDR", sm.SHDR, "tools",
                          _tools(inter) & ~ids.TOOL_PREVIOUS_REFERENCE)),
        ("interleaved-cleared", "CorruptStreamError", "TOOL_INTERLEAVED_REFERENCE cleared in "
         "the sequence header: frame 3 then refers to frame 1, two frames back, which only "
         "that tool allows", lambda: _patched(inter, b"SHDR", sm.SHDR, "tools",
                                              _tools(inter) & ~ids.TOOL_INTERLEAVED_REFERENCE)),
        ("interleaved-three-back", "CorruptStreamError", "frame 4 refers to frame 1, three "
         "frames back (interleaved references reach two)",
         lambda: _patched(inter, b"FHDR", sm.FHDR, "ref_index", 1, nth=4)),
        ("interleaved-key-three-back", "CorruptStreamError", "frame 3 refers to its key frame, "
         "three frames back: in an interleaved stream a frame names one of the two frames "
         "before it", lambda: _patched(inter, b"FHDR", sm.FHDR, "ref_index", 0, nth=3)),
    ]


# --- version 1.7: inter RAHT (colour ref_mode 3, issue 26) ---------------------------------
BASE_STREAM_V17 = "predicted-colour-inter"
VERSION_V17 = "1.7"


def _inter_frame(stream: bytes, nth: int = 1):
    """(voxels, colours, reference colours, depth) of frame nth as decoded."""
    f = _decoded(stream)[nth]
    return f.voxels, f.colours, _colour_references(stream)[nth], f.level


def _forged_inter_weight(stream: bytes) -> bytes:
    """Frame 1's COLR re-coded (plain-Python reference encoder) with the luma weight of the
    first level −1, i.e. d = 9: a prefix its max_bits 3 still parses."""
    from pccodec.attributes import colour_common as cc, colour_syntax as cs
    from pccodec.attributes import raht_common as rc, reference as ref
    from pccodec.attributes.colour_encoder import RDO_LAMBDA
    vox, col, refc, depth = _inter_frame(stream)
    order, codes = cc.decode_order(vox, depth)
    yuv = rc.rgb_to_yuv_fixed(cc.in_decode_order(col, order)).tolist()
    ryuv = rc.rgb_to_yuv_fixed(cc.in_decode_order(refc, order)).tolist()
    weights = [[-1, 8, 8]] * (3 * depth)
    body = ref.encode_raht(yuv, codes.tolist(), depth, rc.qp_step(28), rc.qp_step(34),
                           RDO_LAMBDA, (0, 0, 0), cs.METHOD_RAHT_MIX, ryuv, weights)
    payload = cs.write_header(cs.METHOD_RAHT_MIX, 28, 34, cs.REF_INTER, len(vox)) \
        + bytes([0, 0]) + body
    return _set_colour(stream, 1, payload)


def invalid_streams_v17(inter: bytes) -> list[tuple[str, str, str, Callable[[], bytes]]]:
    """(name, error class, description, () -> stream) of the invalid 1.7 streams; `inter` is
    a key frame and a predicted frame whose lossy colour uses ref_mode 3."""
    return [
        ("colr-inter-in-v1.6", "CorruptStreamError", "the stream is labelled version 1.6 but "
         "frame 1's COLR payload uses ref_mode 3 (inter RAHT), which version 1.7 added",
         lambda: _relabel_minor(inter, 6)),
        ("colr-inter-method-2", "CorruptStreamError", "frame 1's COLR payload says method 2 "
         "with ref_mode 3 (inter RAHT is method 3 only)",
         lambda: _payload_edit(inter, b"COLR", lambda p: _colr_field(p, 1, 2), nth=1)),
        ("colr-inter-past-payload", "CorruptStreamError", "frame 1's COLR payload (ref_mode 3) "
         "cut to two thirds of its length: its residual runs past the payload (CRC and index "
         "updated)", lambda: _payload_edit(inter, b"COLR", lambda p: p[:2 * len(p) // 3],
                                           nth=1, fix_index=True)),
        ("colr-inter-weight-9", "CorruptStreamError", "frame 1's COLR payload (ref_mode 3) "
         "codes the first level's luma weight as d = 9 (8 − d = −1; d must be at most 8)",
         lambda: _forged_inter_weight(inter)),
    ]


# Invalid streams that pin rules the first ones left unstated (issue 28), by base stream.
def _blocked_budget(blk: bytes) -> bytes:
    """Frame 1's BLKM forged to one 256³ block moved by (-15, 0, 0), which drops the voxels
    of its prediction with x < 15, and its num_points set to the point budget counted with
    the prediction *before* block motion: beyond the budget counted after it, as §9 says."""
    from pccodec.errors import PccodecError
    forged = _payload_edit(blk, b"BLKM", lambda p: _forged_blkm(8, 15, [(-15, 0, 0)]),
                           fix_index=True)
    with _captured("apply_block_motion") as calls:
        try:
            _decoded(forged)
        except PccodecError:
            pass                      # frame 1's geometry no longer matches its prediction
    before, after = len(calls[0][0][0]), len(calls[0][2][0])
    assert after < before, "the forged offset must drop voxels off the grid"
    _, chunks = sm.split(forged)
    geom = len(chunks[sm.find(chunks, b"GEOM", 1)].payload)
    return _patched(forged, b"FHDR", sm.FHDR, "num_points", point_budget(geom, before), nth=1)


def _ancillary_first(stream: bytes) -> bytes:
    head, chunks = sm.split(stream)
    return sm.join(head, [sm.RawChunk(b"zzzz", b"an ancillary chunk before SHDR")] + chunks,
                   fix_index=True)


def invalid_streams_rules(short: bytes, point: bytes, blk: bytes, mix: bytes
                          ) -> list[tuple[str, str, str, str, Callable[[], bytes]]]:
    """(name, base, error class, description, () -> stream); `short` is BASE_STREAM, `point`
    valid/v1.0-single-point (colour), `blk` BASE_STREAM_V13, `mix` BASE_STREAM_V12."""
    S, F = sm.SHDR, sm.FHDR
    return [
        ("ancillary-before-shdr", "short", "CorruptStreamError", "an unknown ancillary chunk "
         "(zzzz) between the file header and SHDR, which must be the first chunk",
         lambda: _ancillary_first(short)),
        ("fps-num-zero", "short", "CorruptStreamError", "frame rate numerator 0",
         lambda: _patched(short, b"SHDR", S, "fps_num", 0)),
        ("first-frame-predicted", "short", "CorruptStreamError", "frame 0 says frame_type 1 "
         "(predicted): the first frame of a stream is a key frame",
         lambda: _patched(short, b"FHDR", F, "frame_type", 1, nth=0)),
        ("colr-ref-mode-3", "short", "CorruptStreamError", "frame 1's COLR payload says "
         "ref_mode 3 (undefined)",
         lambda: _payload_edit(short, b"COLR", lambda p: _colr_field(p, 4, 3), nth=1)),
        ("colr-ref-mode-on-key-frame", "short", "CorruptStreamError", "key frame 0's COLR "
         "payload says ref_mode 1: a key frame has no reference colours",
         lambda: _payload_edit(short, b"COLR", lambda p: _colr_field(p, 4, 1), nth=0)),
        ("colour-grid-bits-0", "point", "CorruptStreamError", "colour_format 1 on a grid of 0 "
         "bits (grid_bits 0, each GEOM its flags byte alone): colour needs a grid of at least "
         "1 bit", lambda: _grid_bits_0(point)),
        ("geom-fresh-key-without-carry", "short15", "CorruptStreamError", "key frame 0's "
         "geometry payload sets FLAG_FRESH in a stream labelled 1.5 without "
         "TOOL_CONTEXT_CARRY", lambda: _payload_edit(_relabel_minor(short, 5), b"GEOM",
                                                     lambda p: bytes([p[0] | 0x02]) + p[1:])),
        ("colr-ref-mode-2-raht", "mix", "CorruptStreamError", "the first COLR payload (method "
         "3) says ref_mode 2, which only method 0 has",
         lambda: _payload_edit(mix, b"COLR", lambda p: _colr_field(p, 4, 2))),
        ("blkm-radius-prefix-max-bits", "blk", "CorruptStreamError", "the first BLKM payload "
         "codes radius 31: an Exp-Golomb prefix of exactly max_bits (5) 1s, read in full, and "
         "then a radius above 15", lambda: _payload_edit(
             blk, b"BLKM", lambda p: _forged_blkm(4, 31, []), fix_index=True)),
        ("budget-counts-blocked-prediction", "blk", "LimitExceededError", "predicted frame 1 "
         "announces the point budget of its GEOM payload plus the voxels of its prediction "
         "before block motion; its BLKM moves one 256³ block by (-15, 0, 0), dropping voxels "
         "off the grid, and the budget counts the prediction after block motion",
         lambda: _blocked_budget(blk)),
    ]


def _shdr(data: bytes) -> bytes:
    _, chunks = sm.split(data)
    return chunks[sm.find(chunks, b"SHDR")].payload


def _tools(data: bytes) -> int:
    _, chunks = sm.split(data)
    return struct.unpack_from("<I", chunks[sm.find(chunks, b"SHDR")].payload, 16)[0]


def _frame_count(data: bytes) -> int:
    _, chunks = sm.split(data)
    return struct.unpack_from("<I", chunks[sm.find(chunks, b"SHDR")].payload, 0)[0]


def _payload_len(data: bytes, ctype: bytes) -> int:
    _, chunks = sm.split(data)
    return len(chunks[sm.find(chunks, ctype)].payload)


def _index_size(data: bytes, entry: int) -> int:
    head, chunks = sm.split(data)
    p = chunks[sm.find(chunks, b"FIDX")].payload
    return struct.unpack_from("<I", p, 4 + sm.ENTRY_SIZE * entry + 8)[0]


def _patched_count(data: bytes, delta: int) -> bytes:
    head, chunks = sm.split(data)
    k = sm.find(chunks, b"FHDR")
    n = struct.unpack_from("<I", chunks[k].payload, 12)[0]
    chunks[k] = sm.patch(chunks[k], sm.FHDR, "num_points", n + delta)
    return sm.join(head, chunks)


def write_invalid(out: Path, name: str, error: str, description: str, data: bytes,
                  force: bool, found_by: str = "tools/make_conformance.py",
                  version: str = VERSION) -> str:
    spc = out / f"{name}.spc"
    desc = {"description": description, "error": error, "version": version,
            "found_by": found_by}
    status = write_pair(spc, data, desc, force)
    frozen = json.loads(spc.with_suffix(".json").read_text(encoding="utf-8"))
    problem = conformance.check_invalid(spc, frozen)
    return status + (f"; WARNING, the decoder disagrees: {problem}" if problem else "")


# --- command line -------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description="Generate conformance/valid/ and conformance/invalid/: the valid streams\n"
                    "from synthetic sequences through the current encoder, the invalid ones by\n"
                    "mutating them. Existing streams are frozen and kept (see\n"
                    "conformance/README.md).",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n")[-1])
    p.add_argument("--dir", type=Path, default=conformance.DEFAULT_DIR,
                   help="conformance directory (default: the repository's)")
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help="generate only this feature / invalid stream (repeatable)")
    p.add_argument("--force", action="store_true",
                   help="rewrite existing streams (allowed only before the first release)")
    p.add_argument("--list", action="store_true", help="list what would be generated")
    p.add_argument("--quiet", action="store_true", help="print only problems")
    p.add_argument("--add-invalid", type=Path, metavar="FILE",
                   help="add FILE (e.g. a fuzzer crash) as invalid/NAME.spc; needs --name, "
                        "--error, --description")
    p.add_argument("--name", help="name of the new invalid stream, e.g. fuzz-geom-overrun")
    p.add_argument("--error", help="expected pccodec.errors class, e.g. CorruptStreamError")
    p.add_argument("--description", help="what is wrong with the stream, in one sentence")
    args = p.parse_args(argv)
    say = (lambda *a: None) if args.quiet else print
    valid_dir, invalid_dir = args.dir / "valid", args.dir / "invalid"

    if args.add_invalid:
        if not (args.name and args.error and args.description):
            p.error("--add-invalid needs --name, --error and --description")
        status = write_invalid(invalid_dir, args.name, args.error, args.description,
                               args.add_invalid.read_bytes(), args.force, "fuzzing")
        print(f"invalid/{args.name}: {status}")
        return 0

    wanted = (lambda n: not args.only or n in args.only)
    if args.list:
        for f in FEATURES:
            print(f"valid/{f.filename}: {f.description}")
        return 0
    failures = 0
    for f in FEATURES:
        if not wanted(f.name):
            continue
        spc = valid_dir / f.filename
        if spc.exists() and not args.force:
            say(f"valid/{f.filename}: kept (frozen)")
            continue
        try:
            data = encode_feature(f)
            desc = describe_valid(f, data)
        except Exception as e:  # noqa: BLE001 - report and go on with the other features
            failures += 1
            print(f"valid/{f.filename}: NOT GENERATED: {type(e).__name__}: {e}")
            continue
        say(f"valid/{f.filename}: {write_pair(spc, data, desc, args.force)} "
            f"({len(data)} bytes, frame types {desc['stream']['frame_types']})")

    bases = {k: valid_dir / f"v{VERSION}-{k}.spc"
             for k in (BASE_STREAM, *OTHER_BASES.values())}
    missing = [k for k, path in bases.items() if not path.exists()]
    if missing:
        print(f"invalid/: NOT GENERATED: base streams missing: {', '.join(missing)}")
        return 1
    lod = valid_dir / f"v{VERSION_V11}-{BASE_STREAM_V11}.spc"
    if not lod.exists():
        print(f"invalid/: NOT GENERATED: base stream missing: {lod.name}")
        return 1
    todo = [(*t, bases[OTHER_BASES.get(t[0], BASE_STREAM)], VERSION) for t in invalid_streams(
        *(bases[k].read_bytes() for k in (BASE_STREAM, "geometry-lossless", "max-grid",
                                          "predicted-no-motion")))]
    todo += [(*t, lod, VERSION_V11) for t in invalid_streams_v11(lod.read_bytes())]
    mix = valid_dir / f"v{VERSION_V12}-{BASE_STREAM_V12}.spc"
    if not mix.exists():
        print(f"invalid/: NOT GENERATED: base stream missing: {mix.name}")
        return 1
    todo += [(*t, mix, VERSION_V12) for t in invalid_streams_v12(mix.read_bytes())]
    blk = valid_dir / f"v{VERSION_V13}-{BASE_STREAM_V13}.spc"
    if not blk.exists():
        print(f"invalid/: NOT GENERATED: base stream missing: {blk.name}")
        return 1
    todo += [(*t, blk, VERSION_V13) for t in invalid_streams_v13(blk.read_bytes())]
    prev = valid_dir / f"v{VERSION_V14}-{BASE_STREAM_V14}.spc"
    if not prev.exists():
        print(f"invalid/: NOT GENERATED: base stream missing: {prev.name}")
        return 1
    prev_nomo = valid_dir / f"v{VERSION_V14}-predicted-previous-no-motion.spc"
    todo += [(*t, prev_nomo if t[0] == "prev-ref-without-tool" else prev, VERSION_V14)
             for t in invalid_streams_v14(prev.read_bytes(), prev_nomo.read_bytes())]
    carry = valid_dir / f"v{VERSION_V15}-{BASE_STREAM_V15}.spc"
    if not carry.exists():
        print(f"invalid/: NOT GENERATED: base stream missing: {carry.name}")
        return 1
    intra, short = bases["geometry-lossless"], bases[BASE_STREAM]
    src15 = {"context-carry-without-predicted-frames": intra, "geom-fresh-without-carry": short}
    todo += [(*t, src15.get(t[0], carry), VERSION_V15) for t in invalid_streams_v15(
        carry.read_bytes(), intra.read_bytes(), short.read_bytes())]
    steps = valid_dir / f"v{VERSION_V16}-{BASE_STREAM_V16}.spc"
    if not steps.exists():
        print(f"invalid/: NOT GENERATED: base stream missing: {steps.name}")
        return 1
    nomo = bases["predicted-no-motion"]
    inter = valid_dir / f"v{VERSION_V16}-predicted-interleaved.spc"
    src16 = {"motion-steps-without-skeleton-motion": nomo}
    todo += [(*t, src16.get(t[0], inter if t[0].startswith("interleaved") else steps),
              VERSION_V16) for t in invalid_streams_v16(steps.read_bytes(), nomo.read_bytes(),
                                                        inter.read_bytes())]
    cinter = valid_dir / f"v{VERSION_V17}-{BASE_STREAM_V17}.spc"
    if not cinter.exists():
        print(f"invalid/: NOT GENERATED: base stream missing: {cinter.name}")
        return 1
    todo += [(*t, cinter, VERSION_V17) for t in invalid_streams_v17(cinter.read_bytes())]
    rule_bases = {"short": (short, VERSION), "point": (valid_dir / f"v{VERSION}-single-point.spc",
                                                       VERSION),
                  "short15": (short, VERSION_V15), "blk": (blk, VERSION_V13),
                  "mix": (mix, VERSION_V12)}
    rules = invalid_streams_rules(*(rule_bases[k][0].read_bytes()
                                    for k in ("short", "point", "blk", "mix")))
    todo += [(name, error, description, make, *rule_bases[base])
             for name, base, error, description, make in rules]
    fast = valid_dir / f"v{VERSION_V18}-{BASE_STREAM_V18}.spc"
    if not fast.exists():
        print(f"invalid/: NOT GENERATED: base stream missing: {fast.name}")
        return 1
    todo += [(*t, fast, VERSION_V18) for t in invalid_streams_v18(fast.read_bytes())]
    for name, error, description, make, src, version in todo:
        if not wanted(name):
            continue
        try:
            data = make()
        except ValueError as e:           # the base stream lacks what this mutation needs
            failures += 1
            print(f"invalid/{name}: NOT GENERATED: {e}")
            continue
        status = write_invalid(invalid_dir, name, error, f"{description} (from valid/"
                               f"{src.name})", data, args.force, version=version)
        if "WARNING" in status:
            failures += 1
        if "WARNING" in status or not status.startswith("kept"):
            say(f"invalid/{name}: {status}") if "WARNING" not in status else \
                print(f"invalid/{name}: {status}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

"""The COLR payload header (docs/colour-coding.md §2): its reader and writer side by side, the
methods and reference modes it names, and the first minor version of each method."""
from __future__ import annotations

import numpy as np

from ..bitstream import ids
from ..errors import CorruptStreamError

# --- Payload header (docs/colour-coding.md §2) ----------------------------------------------
PAYLOAD_VERSION = 1
HEADER_SIZE = 10                  # version, method, qp, qp_chroma, ref_mode, reserved (u8 each),
                                  # n_points (u32 LE)
METHOD_PREDICTIVE = 0             # lossless: neighbour prediction + residual coding
METHOD_RAHT = 1                   # lossy: fixed-point RAHT + quantised coefficients
METHOD_RAHT_LOD = 2               # lossy, v1.1: RAHT whose finest levels may carry no coefficients
METHOD_RAHT_MIX = 3               # lossy, v1.2: method 2 with mixed zero-flag probabilities
# The first stream minor version (bitstream.md §2.1) in which each method is legal.
METHOD_MIN_MINOR = {METHOD_PREDICTIVE: ids.MINOR_BASE, METHOD_RAHT: ids.MINOR_BASE,
                    METHOD_RAHT_LOD: ids.MINOR_COLOUR_RAHT_LOD,
                    METHOD_RAHT_MIX: ids.MINOR_COLOUR_RAHT_MIX}
LOD_FIELDS_SIZE = 2               # methods 2, 3: skip_luma, skip_chroma (u8 each) after the header
REF_NONE = 0                      # intra: no reference colours
REF_DIRECT = 1                    # code colour - reference
REF_DPCM = 2                      # code colour - reference, predicted from neighbours' residuals
REF_INTER = 3                     # method 3, v1.7: RAHT predicted from the reference's RAHT
REF_MIN_MINOR = {REF_NONE: ids.MINOR_BASE, REF_DIRECT: ids.MINOR_BASE, REF_DPCM: ids.MINOR_BASE,
                 REF_INTER: ids.MINOR_COLOUR_INTER}
MAX_QP = 63


def read_header(payload: bytes, n_points: int,
                minor: int = ids.VERSION_MINOR) -> tuple[int, int, int, int]:
    """Parse and check the payload header of a stream of minor version `minor`; returns
    (method, qp, qp_chroma, ref_mode)."""
    if len(payload) < HEADER_SIZE:
        raise CorruptStreamError(f"colour payload of {len(payload)} bytes is shorter than its "
                                 f"{HEADER_SIZE}-byte header", chunk="COLR", offset=0)
    version, method, qp, qp_chroma, ref_mode, reserved = payload[:6]
    n = int.from_bytes(payload[6:10], "little")
    if version != PAYLOAD_VERSION:
        raise CorruptStreamError(f"colour payload version {version}, expected {PAYLOAD_VERSION}",
                                 chunk="COLR", offset=0)
    if METHOD_MIN_MINOR.get(method, 256) > minor:
        raise CorruptStreamError(f"colour method {method} unknown in a version 1.{minor} stream",
                                 chunk="COLR", offset=1)
    lossless = method == METHOD_PREDICTIVE
    for off, q in ((2, qp), (3, qp_chroma)):
        if q > MAX_QP or (lossless and q != 0) or (not lossless and q == 0):
            raise CorruptStreamError(f"colour qp {q} not legal with method {method}",
                                     chunk="COLR", offset=off)
    if (REF_MIN_MINOR.get(ref_mode, 256) > minor or (not lossless and ref_mode == REF_DPCM)
            or (ref_mode == REF_INTER and method != METHOD_RAHT_MIX)):
        raise CorruptStreamError(f"colour reference mode {ref_mode} not legal", chunk="COLR",
                                 offset=4)
    if reserved != 0:
        raise CorruptStreamError("colour header reserved byte is not zero", chunk="COLR",
                                 offset=5)
    if n != n_points:
        raise CorruptStreamError(f"colour payload is for {n} points, geometry has {n_points}",
                                 chunk="COLR", offset=6)
    return method, qp, qp_chroma, ref_mode


METHOD_NAMES = {METHOD_PREDICTIVE: "lossless", METHOD_RAHT: "raht", METHOD_RAHT_LOD: "raht-lod",
                METHOD_RAHT_MIX: "raht-mix"}
REF_NAMES = {REF_NONE: "", REF_DIRECT: " +ref", REF_DPCM: " +ref-dpcm", REF_INTER: " +inter"}


def describe(payload: bytes) -> str:
    """One line on how a colour payload is coded, from its header alone (no decoding), e.g.
    'raht-mix qp 40/52 +ref'; 'unknown' when the header does not parse."""
    if len(payload) < HEADER_SIZE or payload[0] != PAYLOAD_VERSION:
        return "unknown"
    method, qp, qp_chroma, ref_mode = payload[1:5]
    name = METHOD_NAMES.get(method, f"method {method}")
    q = f" qp {qp}/{qp_chroma}" if method != METHOD_PREDICTIVE else ""
    return name + q + REF_NAMES.get(ref_mode, f" ref {ref_mode}")


def write_header(method: int, qp: int, qp_chroma: int, ref_mode: int, n_points: int) -> bytes:
    return bytes([PAYLOAD_VERSION, method, qp, qp_chroma, ref_mode, 0]) \
        + int(n_points).to_bytes(4, "little")


def has_skip_levels(method: int) -> bool:
    return method in (METHOD_RAHT_LOD, METHOD_RAHT_MIX)


def body_start(method: int) -> int:
    """Offset of the range-coded body: after the header, and for methods 2, 3 the level
    fields."""
    return HEADER_SIZE + (LOD_FIELDS_SIZE if has_skip_levels(method) else 0)


def read_skip_levels(payload: bytes, method: int, depth: int) -> tuple[int, int]:
    """(skip_luma, skip_chroma): how many of the finest binary RAHT levels carry no luma /
    chroma coefficients (methods 2, 3; 0, 0 for method 1). Each must be at most 3·depth."""
    if not has_skip_levels(method):
        return 0, 0
    if len(payload) < HEADER_SIZE + LOD_FIELDS_SIZE:
        raise CorruptStreamError("colour payload ends inside its level fields", chunk="COLR",
                                 offset=len(payload))
    skips = payload[HEADER_SIZE], payload[HEADER_SIZE + 1]
    for k, v in enumerate(skips):
        if v > 3 * depth:
            raise CorruptStreamError(f"colour skips {v} RAHT levels, the tree has {3 * depth}",
                                     chunk="COLR", offset=HEADER_SIZE + k)
    return skips[0], skips[1]


def skip_array(skip_luma: int, skip_chroma: int) -> np.ndarray:
    """Per channel (Y, Cb, Cr): levels b below this carry no coefficient."""
    return np.array([skip_luma, skip_chroma, skip_chroma], dtype=np.int64)

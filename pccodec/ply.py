"""PLY point clouds in and out, with numpy only (the decoder writes PLY too).

Reads binary (little/big endian) and ASCII PLY: the `vertex` element's x/y/z (any numeric type)
and red/green/blue as uchar. Other vertex properties are ignored and reported in `notes`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PlyError

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_COLOUR_SPELLINGS = {"r", "g", "b", "diffuse_red", "diffuse_green", "diffuse_blue",
                     "R", "G", "B", "Red", "Green", "Blue"}
_MAX_HEADER = 1 << 16


@dataclass
class PointCloud:
    """N×3 positions (float64 as read) and optional N×3 uint8 colours."""

    positions: np.ndarray
    colours: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.positions.shape[0])


def _parse_header(raw: bytes, path: Path) -> tuple[str, list[tuple[str, int, list]], int]:
    if not raw.startswith(b"ply"):
        raise PlyError(f"{path}: not a PLY file (no 'ply' magic)")
    end = raw.find(b"end_header", 0, _MAX_HEADER)
    if end < 0:
        raise PlyError(f"{path}: PLY header has no end_header")
    nl = raw.find(b"\n", end)
    if nl < 0:
        raise PlyError(f"{path}: PLY header is truncated")
    try:
        lines = raw[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise PlyError(f"{path}: PLY header is not ASCII") from None
    fmt = None
    elements: list[tuple[str, int, list]] = []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            try:
                count = int(words[2])
            except ValueError:
                raise PlyError(f"{path}: bad element count {words[2]!r}") from None
            if count < 0:
                raise PlyError(f"{path}: negative element count")
            elements.append((words[1], count, []))
        elif words[0] == "property" and elements:
            if len(words) >= 2 and words[1] == "list":
                elements[-1][2].append(("list", words[-1], words[2:4]))
            elif len(words) == 3:
                if words[1] not in _TYPES:
                    raise PlyError(f"{path}: unknown property type {words[1]!r}")
                elements[-1][2].append((words[1], words[2], None))
            else:
                raise PlyError(f"{path}: bad property line {line!r}")
        else:
            raise PlyError(f"{path}: bad PLY header line {line!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise PlyError(f"{path}: unsupported PLY format {fmt!r}")
    return fmt, elements, nl + 1


def read_ply(path: str | Path) -> PointCloud:
    """Read one PLY point cloud. Raises PlyError with the reason on anything malformed."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise PlyError(f"{path}: no such file") from None
    except OSError as e:
        raise PlyError(f"{path}: cannot read: {e.strerror}") from None
    fmt, elements, body = _parse_header(raw, path)
    if not elements or elements[0][0] != "vertex":
        raise PlyError(f"{path}: the first PLY element must be 'vertex'")
    _, count, props = elements[0]
    names = [p[1] for p in props]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise PlyError(f"{path}: PLY property {repeated[0]!r} is declared more than once")
    for axis in "xyz":
        if axis not in names:
            raise PlyError(f"{path}: PLY has no '{axis}' property")
    if any(p[0] == "list" for p in props):
        raise PlyError(f"{path}: list properties in 'vertex' are not supported")
    notes = []
    colour = [c for c in ("red", "green", "blue") if c in names]
    if colour and len(colour) != 3:
        raise PlyError(f"{path}: colour needs all of red, green, blue")
    for p in props:
        if p[1] in ("red", "green", "blue") and _TYPES[p[0]] != "u1":
            raise PlyError(f"{path}: colour property {p[1]!r} is {p[0]}; pccodec reads uchar "
                           f"colours only (convert float colours to 0..255 uchar)")
    if not colour and any(n in _COLOUR_SPELLINGS for n in names):
        raise PlyError(f"{path}: colour must be named red/green/blue (uchar); found "
                       f"{[n for n in names if n in _COLOUR_SPELLINGS]}")
    extra = [n for n in names if n not in ("x", "y", "z", "red", "green", "blue")]
    if extra:
        notes.append(f"{path.name}: ignored properties {', '.join(extra)}")

    if fmt == "ascii":
        data = _read_ascii(raw[body:], count, len(props), path)
        cols = {n: data[:, i] for i, n in enumerate(names)}
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(n, order + _TYPES[t]) for t, n, _ in props])
        need = dtype.itemsize * count
        if len(raw) - body < need:
            raise PlyError(f"{path}: PLY body is truncated ({len(raw) - body} of {need} bytes)")
        arr = np.frombuffer(raw, dtype=dtype, count=count, offset=body)
        cols = {n: arr[n] for n in names}
    pos = np.empty((count, 3), dtype=np.float64)
    for i, axis in enumerate("xyz"):
        pos[:, i] = cols[axis]
    if not np.all(np.isfinite(pos)):
        raise PlyError(f"{path}: coordinates contain NaN or infinity")
    col = None
    if colour:
        c = np.empty((count, 3), dtype=np.float64)
        for i, n in enumerate(("red", "green", "blue")):
            c[:, i] = cols[n]
        if np.any((c < 0) | (c > 255) | (c != np.floor(c))):
            raise PlyError(f"{path}: colour values must be integers 0..255")
        col = c.astype(np.uint8)
    return PointCloud(pos, col, notes)


def _read_ascii(body: bytes, count: int, nprops: int, path: Path) -> np.ndarray:
    if count == 0:
        return np.zeros((0, nprops))
    try:
        values = np.array(body.split(), dtype=np.float64)
    except ValueError:
        raise PlyError(f"{path}: non-numeric value in ASCII PLY body") from None
    if values.size < count * nprops:
        raise PlyError(f"{path}: ASCII PLY body is truncated")
    # Extra elements (faces) may follow the vertices; only the first count rows are ours.
    return values[: count * nprops].reshape(count, nprops)


def write_ply(path: str | Path, positions: np.ndarray, colours: np.ndarray | None = None,
              *, ascii: bool = False) -> None:
    """Write a binary little-endian (or ASCII) PLY. Integer-valued positions are written as
    int32 when they fit, float32 where float32 is exact, float64 otherwise."""
    pos = np.asarray(positions)
    n = pos.shape[0]
    if np.issubdtype(pos.dtype, np.integer) and n and np.abs(pos).max() < 2**31:
        ptype, pdt = "int", "<i4"
    elif np.issubdtype(pos.dtype, np.integer) or np.array_equal(pos.astype(np.float32), pos):
        ptype, pdt = "float", "<f4"
    else:
        ptype, pdt = "double", "<f8"
    fields = [("x", pdt), ("y", pdt), ("z", pdt)]
    header = ["ply", "format " + ("ascii" if ascii else "binary_little_endian") + " 1.0",
              "comment written by pccodec", f"element vertex {n}",
              f"property {ptype} x", f"property {ptype} y", f"property {ptype} z"]
    if colours is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    header.append("end_header")
    arr = np.empty(n, dtype=np.dtype(fields))
    for i, axis in enumerate("xyz"):
        arr[axis] = pos[:, i]
    if colours is not None:
        for i, c in enumerate(("red", "green", "blue")):
            arr[c] = colours[:, i]
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        if ascii:
            fmt = " ".join(["%d" if ptype == "int" else "%.9g"] * 3 + (["%d"] * 3 if colours is not None else []))
            np.savetxt(f, np.column_stack([arr[name] for name, _ in fields]), fmt=fmt)
        else:
            f.write(arr.tobytes())

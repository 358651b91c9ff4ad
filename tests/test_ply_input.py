"""PLY reading/writing, INPUT resolution and voxelisation, including every kind of bad input."""
import numpy as np
import pytest

from pccodec.errors import InputError, PlyError
from pccodec.ply import read_ply, write_ply
from pccodec.sequence_input import resolve_input
from pccodec.voxelize import choose_grid, merge_duplicates


def _ply(path, header_props, body, fmt="ascii", count=None):
    n = count if count is not None else (len(body) if fmt == "ascii" else 0)
    head = f"ply\nformat {fmt} 1.0\nelement vertex {n}\n" + "".join(
        f"property {t} {p}\n" for t, p in header_props) + "end_header\n"
    data = head.encode() + ("".join(" ".join(map(str, r)) + "\n" for r in body).encode()
                            if fmt == "ascii" else body)
    path.write_bytes(data)
    return path


def test_binary_roundtrip_int_and_float(tmp_path):
    rng = np.random.default_rng(0)
    pos = rng.integers(0, 1024, size=(500, 3))
    col = rng.integers(0, 256, size=(500, 3), dtype=np.uint8)
    write_ply(tmp_path / "a.ply", pos, col)
    pc = read_ply(tmp_path / "a.ply")
    assert np.array_equal(pc.positions, pos) and np.array_equal(pc.colours, col)
    fpos = rng.normal(size=(100, 3))
    write_ply(tmp_path / "b.ply", fpos)
    pc = read_ply(tmp_path / "b.ply")
    assert np.array_equal(pc.positions, fpos) and pc.colours is None


def test_ascii_with_extra_properties_and_faces(tmp_path):
    p = tmp_path / "a.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                 "property float z\nproperty float nx\nproperty uchar red\nproperty uchar green\n"
                 "property uchar blue\nelement face 1\nproperty list uchar int vertex_indices\n"
                 "end_header\n1 2 3 0.5 10 20 30\n4 5 6 0.5 40 50 60\n3 0 1 1\n")
    pc = read_ply(p)
    assert pc.positions.tolist() == [[1, 2, 3], [4, 5, 6]]
    assert pc.colours.tolist() == [[10, 20, 30], [40, 50, 60]]
    assert any("nx" in n for n in pc.notes)


def test_big_endian(tmp_path):
    arr = np.array([(1.0, 2.0, 3.0)], dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4")])
    p = _ply(tmp_path / "be.ply", [("float", "x"), ("float", "y"), ("float", "z")],
             arr.tobytes(), fmt="binary_big_endian", count=1)
    assert read_ply(p).positions.tolist() == [[1, 2, 3]]


@pytest.mark.parametrize("props, body, match", [
    ([("float", "x"), ("float", "y")], [[1, 2]], "no 'z'"),
    ([("float", "x"), ("float", "y"), ("float", "z")], [[1, "nan", 2]], "NaN"),
    ([("float", "x"), ("float", "y"), ("float", "z")], [[1, "inf", 2]], "NaN or infinity"),
    ([("float", "x"), ("float", "y"), ("float", "z"), ("float", "red"), ("float", "green"),
      ("float", "blue")], [[1, 2, 3, 0.5, 0.5, 0.5]], "uchar"),
    ([("float", "x"), ("float", "y"), ("float", "z"), ("uchar", "r"), ("uchar", "g"),
      ("uchar", "b")], [[1, 2, 3, 1, 1, 1]], "red/green/blue"),
    ([("float", "x"), ("float", "y"), ("float", "z")], [[1, 2]], "truncated"),
])
def test_bad_ply(tmp_path, props, body, match):
    p = _ply(tmp_path / "bad.ply", props, body, count=1)
    with pytest.raises(PlyError, match=match):
        read_ply(p)


def test_not_ply_and_missing(tmp_path):
    (tmp_path / "x.ply").write_bytes(b"\x89PNG....")
    with pytest.raises(PlyError, match="not a PLY"):
        read_ply(tmp_path / "x.ply")
    with pytest.raises(PlyError, match="no such file"):
        read_ply(tmp_path / "missing.ply")
    (tmp_path / "h.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\n")
    with pytest.raises(PlyError, match="end_header"):
        read_ply(tmp_path / "h.ply")
    p = _ply(tmp_path / "t.ply", [("float", "x"), ("float", "y"), ("float", "z")], b"\0" * 5,
             fmt="binary_little_endian", count=1)
    with pytest.raises(PlyError, match="truncated"):
        read_ply(p)


def test_zero_point_ply(tmp_path):
    write_ply(tmp_path / "e.ply", np.zeros((0, 3), dtype=np.int64))
    assert len(read_ply(tmp_path / "e.ply")) == 0


def test_resolve_input(tmp_path):
    for i in (1, 2, 10):
        write_ply(tmp_path / f"f_{i}.ply", np.zeros((1, 3)))
    (tmp_path / "notes.txt").write_text("x")
    names = [p.name for p in resolve_input(str(tmp_path))]
    assert names == ["f_1.ply", "f_2.ply", "f_10.ply"]                 # natural sort
    assert [p.name for p in resolve_input(str(tmp_path / "f_*.ply"))] == names
    assert [p.name for p in resolve_input(str(tmp_path / "f_%d.ply"), first=1, count=2)] == \
        ["f_1.ply", "f_2.ply"]
    assert [p.name for p in resolve_input(str(tmp_path), first=1, count=1)] == ["f_2.ply"]
    with pytest.raises(InputError):
        resolve_input(str(tmp_path / "f_%d.ply"), first=1, count=5)
    with pytest.raises(InputError):
        resolve_input(str(tmp_path / "nothing"))
    with pytest.raises(InputError):
        resolve_input(str(tmp_path / "*.xyz"))


def test_grid_choice():
    ints = [np.array([[0, 0, 0], [1000, 5, 7.0]])]
    g = choose_grid(ints)
    assert g.voxel_size == 1 and g.bits == 10 and "integer" in g.reason
    assert np.array_equal(g.quantise(ints[0]), [[0, 0, 0], [1000, 5, 7]])
    floats = [np.array([[0.1, 0.2, 0.3], [1.1, 2.2, 0.4]])]
    g = choose_grid(floats)
    assert g.bits == 10
    q = g.quantise(floats[0])
    assert q.max() == 1023 and q.min() == 0
    g = choose_grid(floats, bits=4)
    assert g.quantise(floats[0]).max() == 15
    g = choose_grid(floats, voxel_size=0.5)
    assert np.abs(g.quantise(floats[0]) * 0.5 + np.asarray(g.origin) - floats[0]).max() <= 0.25
    with pytest.raises(InputError):
        choose_grid(ints, voxel_size=1e-9)                  # does not fit 2^21
    with pytest.raises(InputError):
        choose_grid(ints, voxel_size=1, bits=3)
    with pytest.raises(InputError):
        choose_grid(ints, voxel_size=-1)
    with pytest.raises(InputError):
        choose_grid(ints, bits=40)
    with pytest.raises(InputError):    # a frame outside the grid chosen for others
        choose_grid(ints).quantise(np.array([[5000.0, 0, 0]]))


def test_merge_duplicates_averages_colour():
    vox = np.array([[1, 1, 1], [0, 0, 0], [1, 1, 1], [1, 1, 1]])
    col = np.array([[10, 0, 255], [5, 5, 5], [11, 0, 255], [12, 1, 254]], dtype=np.uint8)
    u, c = merge_duplicates(vox, col)
    assert u.tolist() == [[0, 0, 0], [1, 1, 1]]
    assert c.tolist() == [[5, 5, 5], [11, 0, 255]]        # (33+1)//3=11, (1+1)//3=0, 764→255
    u, c = merge_duplicates(np.zeros((0, 3), dtype=np.int64), None)
    assert u.shape == (0, 3) and c is None


def test_grid_kernels_match_their_numpy_forms():
    from pccodec.voxelize import _bounds_kernel, _quantise_kernel
    rng = np.random.default_rng(3)
    for pos in (rng.normal(0, 50, (5000, 3)),                    # floats
                rng.integers(-300, 300, (5000, 3)).astype(np.float64),
                np.round(rng.normal(0, 20, (5000, 3)) * 2) / 2):  # exact halves: rounding ties
        lo, hi, integer = _bounds_kernel(pos)
        assert np.array_equal(lo, pos.min(axis=0)) and np.array_equal(hi, pos.max(axis=0))
        assert integer == np.array_equal(pos, np.round(pos))
        origin, vs = pos.min(axis=0) - 0.25, 0.5
        q, qmin, qmax = _quantise_kernel(pos, origin, vs)
        ref = np.floor((pos - origin) / vs + 0.5).astype(np.int64)
        assert np.array_equal(q, ref) and (qmin, qmax) == (ref.min(), ref.max())

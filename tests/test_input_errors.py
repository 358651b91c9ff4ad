"""Bad input on the encoding side is one typed error (InputError, or its PlyError) and, from a CLI,
one line and a non-zero exit: never a ValueError or TypeError from deep inside."""
import io

import numpy as np
import pytest

import pccodec
from pccodec.cli import spc_encode
from pccodec.errors import InputError, PlyError
from pccodec.ply import read_ply, write_ply
from pccodec.sequence_encoder import EncoderOptions, SequenceEncoder
from pccodec.voxelize import choose_grid

POS = np.random.default_rng(5).integers(0, 40, size=(200, 3)).astype(float)


@pytest.mark.parametrize("kw", [
    dict(fps="abc"), dict(fps=float("nan")), dict(fps=(30,)), dict(fps=(30.5, 1)),
    dict(voxel_size="2"), dict(bits="9"), dict(bits=9.5), dict(colour_qp="a"),
    dict(tolerance="1"), dict(prune="4"), dict(max_gop="8"), dict(gop_threshold=[]),
    dict(threads="2"), dict(skeleton=5)])
def test_bad_option_is_an_input_error(tmp_path, kw):
    with pytest.raises(InputError):
        pccodec.encode([POS, POS + 1], tmp_path / "o.spc", **kw)


@pytest.mark.parametrize("frames", [5, [[["a", "b", "c"]]], [[[1, 2, 3], [1, 2]]],
                                    [(POS, None, None)], [{}], [b"abc"]])
def test_bad_frames_are_an_input_error(tmp_path, frames):
    with pytest.raises(InputError):
        pccodec.encode(frames, tmp_path / "o.spc", intra_only=True)


def test_repeated_ply_property_is_a_ply_error(tmp_path):
    head = ("ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n")
    (tmp_path / "d.ply").write_bytes(head.encode() + bytes(16))
    with pytest.raises(PlyError, match="more than once"):
        read_ply(tmp_path / "d.ply")


def test_sequence_encoder_frame_count_is_an_input_error():
    grid = choose_grid([POS])
    enc = SequenceEncoder(io.BytesIO(), grid, 1, (30, 1), False, EncoderOptions(intra_only=True))
    vox = np.unique(grid.quantise(POS), axis=0)
    enc.add_frame(vox, None)
    with pytest.raises(InputError):
        enc.add_frame(vox, None)
    enc2 = SequenceEncoder(io.BytesIO(), grid, 2, (30, 1), False, EncoderOptions(intra_only=True))
    with pytest.raises(InputError):
        enc2.close()


@pytest.mark.parametrize("args", [["--fps", "abc"], ["--fps", "nan"], ["--colour-qp", "99"],
                                  ["--no-such-option"]])
def test_cli_prints_one_line_and_fails(tmp_path, capsys, args):
    write_ply(tmp_path / "a.ply", POS)
    argv = [str(tmp_path / "a.ply"), "-o", str(tmp_path / "o.spc"), "--quiet", *args]
    try:
        rc = spc_encode.main(argv)
    except SystemExit as e:          # argparse's own exit, through the one-line error
        rc = e.code
    err = capsys.readouterr().err
    assert rc != 0
    assert err.count("\n") == 1 and err.startswith("spc-encode: error: ")

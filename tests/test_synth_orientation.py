"""Generated sequences in any orientation (--rotate, --roll) and the other CMU joint naming."""
import numpy as np

from pccodec.datasets import REPO_ROOT
from pccodec.motion.skeleton_io import read_skeleton_json
from pccodec.ply import read_ply
from pccodec.synth.bvh import read_bvh
from pccodec.synth.sequence import make_sequence

CARTWHEEL = REPO_ROOT / "assets" / "cmu-mocap" / "49_06_cartwheel_excerpt.bvh"


def test_the_other_cmu_naming_reads_as_131_01s():
    clip = read_bvh(CARTWHEEL)
    ref = read_bvh(REPO_ROOT / "assets" / "cmu-mocap" / "131_01.bvh")
    assert clip.names == ref.names          # same skeleton, same order, once renamed
    assert clip.motion.shape == (14, 96)


def test_rotated_and_rolled_sequence_keeps_its_skeleton_on_the_body(tmp_path):
    kw = dict(frames=3, fps=10.0, bits=7, density=2.0, seed=0, png=False)
    plain = make_sequence(out_dir=tmp_path / "a", **kw)
    turned = make_sequence(out_dir=tmp_path / "b", rotate_seed=7, roll_deg=90.0, **kw)
    a, b = read_skeleton_json(plain.skeleton_path), read_skeleton_json(turned.skeleton_path)
    meta = b.extra
    assert meta["rotate_seed"] == 7 and meta["roll_deg"] == 90.0
    up = np.asarray(meta["up_axis"])
    assert abs(np.linalg.norm(up) - 1) < 1e-5 and abs(up[1]) < 0.999
    for t in range(3):
        pts = read_ply(turned.ply_paths[t]).positions
        d = np.min(np.linalg.norm(pts[None] - b.positions[t][:, None], axis=2), axis=1)
        assert d.max() < 0.08 * b.units_per_metre       # every joint near its body
    # Bone lengths (in metres) do not change with the turn.
    la = np.linalg.norm(np.diff(a.positions[0], axis=0), axis=1) / a.units_per_metre
    lb = np.linalg.norm(np.diff(b.positions[0], axis=0), axis=1) / b.units_per_metre
    assert np.allclose(la, lb, atol=1e-6)
    # The last frame is rolled 90 degrees from the first: the trunk turned with it.
    trunk = b.positions[:, 0] - b.positions[:, 11]
    cos = trunk[0] @ trunk[2] / np.linalg.norm(trunk[0]) / np.linalg.norm(trunk[2])
    assert cos < 0.5

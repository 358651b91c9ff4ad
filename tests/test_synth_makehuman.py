"""Ground-truth MakeHuman sequences driven by CMU mocap (pccodec.synth), small and fast."""
from __future__ import annotations

import numpy as np
import pytest

from pccodec.motion.skeleton_io import read_skeleton_json
from pccodec.motion.skeleton_model import JOINT_NAMES, PARENTS
from pccodec.ply import read_ply
from pccodec.synth.checks import bone_length_spread, joint_surface_distances_m
from pccodec.synth.bvh import read_bvh, sample_clip
from pccodec.synth.sequence import DEFAULT_BVH, make_sequence

def shared_voxel_fraction(a, b) -> float:
    """|A ∩ B| / |A ∪ B| for the voxel sets of two PLY files."""
    sa = {tuple(p) for p in read_ply(a).positions.astype(np.int64)}
    sb = {tuple(p) for p in read_ply(b).positions.astype(np.int64)}
    return len(sa & sb) / len(sa | sb)


SMALL = dict(frames=5, fps=10.0, bits=9, density=2.0)


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    return make_sequence("makehuman", out_dir=tmp_path_factory.mktemp("mh"), seed=3, png=False,
                         **SMALL)


def test_writes_frames_and_a_valid_skeleton_file(walk):
    assert [p.name for p in walk.ply_paths] == [f"frame_{i:04d}.ply" for i in range(5)]
    skel = read_skeleton_json(walk.skeleton_path)
    assert skel.joint_names == JOINT_NAMES and skel.parents == PARENTS
    assert skel.positions.shape == (5, 20, 3)
    assert skel.units_per_metre == pytest.approx(walk.units_per_metre)
    assert skel.extra["frames"] == [p.name for p in walk.ply_paths]
    assert skel.extra["body_height_m"] == pytest.approx(1.75)   # the --height given
    for path in walk.ply_paths:
        cloud = read_ply(path)
        # Integer voxel coordinates inside the 2^9 grid, with colours.
        assert np.array_equal(cloud.positions, np.round(cloud.positions))
        assert cloud.positions.min() >= 0 and cloud.positions.max() < 512
        assert len(np.unique(cloud.positions, axis=0)) == len(cloud)
        assert cloud.colours is not None and len(cloud) > 20_000


def test_joints_lie_inside_the_body(walk):
    d = joint_surface_distances_m(walk.ply_paths, walk.skeleton_path)
    assert d.max() < 0.08, dict(zip(JOINT_NAMES, d.max(axis=0).round(3)))


def test_bone_lengths_stay_constant(walk):
    assert bone_length_spread(walk.skeleton_path).max() < 0.01


def test_body_is_person_sized_and_moves(walk):
    skel = read_skeleton_json(walk.skeleton_path)
    pos = skel.positions / skel.units_per_metre
    head_to_foot = pos[:, 9, 1] - np.minimum(pos[:, 15, 1], pos[:, 19, 1])
    assert np.all((head_to_foot > 1.3) & (head_to_foot < 1.75))
    # The busiest window of the walk clip: the body travels, at a walking pace.
    travel = np.linalg.norm(pos[-1, 11, [0, 2]] - pos[0, 11, [0, 2]])
    assert 0.3 < travel < 1.2            # metres in 0.4 s


def test_root_travel_follows_the_mocap_scaled_by_leg_length(walk):
    clip = read_bvh(DEFAULT_BVH)
    start = read_skeleton_json(walk.skeleton_path).extra["start_s"]
    _, pos = sample_clip(clip, start + np.array([0.0, 0.4]))
    hips = clip.index("Hips")
    bvh_travel = np.linalg.norm(pos[1, hips, [0, 2]] - pos[0, hips, [0, 2]])
    skel = read_skeleton_json(walk.skeleton_path)
    p = skel.positions / skel.units_per_metre
    mh_travel = np.linalg.norm(p[-1, 11, [0, 2]] - p[0, 11, [0, 2]])
    ratio = mh_travel / bvh_travel
    # CMU units are ~0.056 m; the leg-length ratio lands near that.
    assert 0.045 < ratio < 0.07


def test_same_seed_same_bytes_other_seed_other_points(tmp_path):
    args = dict(SMALL, frames=2, png=True)
    a = make_sequence("makehuman", out_dir=tmp_path / "a", seed=7, **args)
    b = make_sequence("makehuman", out_dir=tmp_path / "b", seed=7, **args)
    c = make_sequence("makehuman", out_dir=tmp_path / "c", seed=8, **args)
    for pa, pb in zip(a.ply_paths + [a.skeleton_path, a.png_path],
                      b.ply_paths + [b.skeleton_path, b.png_path]):
        assert pa.read_bytes() == pb.read_bytes(), pa.name
    assert a.ply_paths[0].read_bytes() != c.ply_paths[0].read_bytes()
    # The seed changes the sampling only, not the motion.
    assert a.skeleton_path.read_text().split('"seed"')[0] == \
        c.skeleton_path.read_text().split('"seed"')[0]


def test_fixed_sampling_keeps_points_resampling_renews_them(tmp_path):
    # Standing still at the end of the clip, 1 ms apart: with a fixed sampling most voxels
    # are shared (measured 0.94), with new samples per frame (like a capture) fewer (0.64).
    args = dict(frames=2, fps=1000.0, bits=9, density=2.0, seed=1, png=False, start=8.0)
    fixed = make_sequence("makehuman", out_dir=tmp_path / "f", fixed_sampling=True, **args)
    fresh = make_sequence("makehuman", out_dir=tmp_path / "r", **args)
    assert shared_voxel_fraction(*fixed.ply_paths) > 0.85
    assert shared_voxel_fraction(*fresh.ply_paths) < 0.75


def test_noise_moves_points_off_the_surface(tmp_path):
    args = dict(frames=1, bits=9, density=2.0, seed=1, png=False, start=5.0)
    clean = make_sequence("makehuman", out_dir=tmp_path / "c", **args)
    noisy = make_sequence("makehuman", out_dir=tmp_path / "n", noise_mm=15.0, **args)
    # Scattered points occupy more voxels than the clean surface at the same sample count.
    assert len(read_ply(noisy.ply_paths[0])) > 1.1 * len(read_ply(clean.ply_paths[0]))


def test_colours_travel_with_the_skin(walk):
    # The pattern is a function of the rest-pose surface, so its colour statistics barely
    # change from frame to frame while the body moves.
    first = read_ply(walk.ply_paths[0]).colours.astype(float)
    last = read_ply(walk.ply_paths[-1]).colours.astype(float)
    assert first.std(axis=0).min() > 20
    np.testing.assert_allclose(first.mean(axis=0), last.mean(axis=0), atol=6)

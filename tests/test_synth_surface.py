"""Surface sampling, voxelisation, rotation helper and procedural colours (pccodec.synth)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pccodec.errors import InputError
from pccodec.synth import surface
from pccodec.synth.geometry import align_rotation
from pccodec.synth.patterns import body_colours, value_noise

# Two triangles; the second has three times the area of the first.
VERTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 1], [3, 3, 1], [5, 0, 1]], float)
FACES = np.array([[0, 1, 2], [3, 4, 5]])


def test_samples_are_on_the_triangles_and_area_weighted():
    rng = np.random.default_rng(1)
    areas = surface.triangle_areas(VERTS, FACES)
    np.testing.assert_allclose(areas, [0.5, 3.0])
    tri, bary = surface.sample_triangles(rng, areas, 70_000)
    assert np.all(bary >= 0) and np.allclose(bary.sum(axis=1), 1.0)
    share = np.mean(tri == 1)
    assert abs(share - 3.0 / 3.5) < 0.01
    pts = surface.interpolate(VERTS, FACES, tri, bary)
    first = pts[tri == 0]
    assert np.all(first[:, 2] == 0) and np.all(first[:, 0] + first[:, 1] <= 1 + 1e-12)
    # Uniform over the unit triangle: the centroid of the samples is the centroid (1/3, 1/3).
    np.testing.assert_allclose(first[:, :2].mean(axis=0), [1 / 3, 1 / 3], atol=0.01)


def test_sampling_is_deterministic_per_seed():
    areas = surface.triangle_areas(VERTS, FACES)
    a = surface.sample_triangles(np.random.default_rng(5), areas, 1000)
    b = surface.sample_triangles(np.random.default_rng(5), areas, 1000)
    c = surface.sample_triangles(np.random.default_rng(6), areas, 1000)
    assert np.array_equal(a[1], b[1]) and not np.array_equal(a[1], c[1])


def test_voxelise_merges_points_in_one_voxel():
    pts = np.array([[0.1, 0.1, 0.1], [0.2, 0.05, 0.0], [1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    vox, first = surface.voxelise(pts, 10.0, np.zeros(3), 6)
    assert vox.dtype == np.int32
    np.testing.assert_array_equal(vox, [[0, 0, 0], [1, 1, 1], [2, 1, 0], [10, 20, 30]])
    np.testing.assert_array_equal(first, [3, 0, 1, 2])
    with pytest.raises(InputError, match="outside"):
        surface.voxelise(pts, 100.0, np.zeros(3), 6)


def test_align_rotation():
    rng = np.random.default_rng(2)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        r = align_rotation(a, b)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(r @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
    r = align_rotation([0, 1, 0], [0, -1, 0])
    np.testing.assert_allclose(r @ [0, 1, 0], [0, -1, 0], atol=1e-12)


def test_noise_is_smooth_bounded_and_fixed():
    p = np.random.default_rng(3).uniform(-1, 1, (5000, 3))
    n = value_noise(p, 0.05)
    assert n.min() >= 0 and n.max() <= 1 and n.std() > 0.1
    np.testing.assert_array_equal(n, value_noise(p, 0.05))
    # Nearby points (0.5 mm apart on 5 cm features) get nearly the same value.
    assert np.abs(value_noise(p + 0.0005, 0.05) - n).max() < 0.1


def test_body_colours_have_regions_and_detail():
    rng = np.random.default_rng(4)
    p = rng.uniform([-0.3, 0, -0.2], [0.3, 1.8, 0.2], (4000, 3))
    region = rng.integers(0, 4, 4000)
    c = body_colours(p, region)
    assert c.dtype == np.uint8 and c.shape == (4000, 3)
    means = [c[region == r].mean(axis=0) for r in range(4)]
    # Skin, shirt, trousers and shoes differ on average; each varies inside.
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.abs(means[i] - means[j]).max() > 20
        assert c[region == i].std(axis=0).max() > 3
    np.testing.assert_array_equal(c, body_colours(p, region))


def test_front_back_finds_the_nearest_surface_on_either_side():
    # A box 2 × 2 × 1 (z from -0.25 to 0.75) inside a bigger one: the inner faces are nearer.
    outer, inner = trimesh.creation.box((4, 4, 3)), trimesh.creation.box((2, 2, 1))
    inner.apply_translation((0, 0, 0.25))
    v = np.vstack([outer.vertices, inner.vertices])
    f = np.vstack([outer.faces, inner.faces + len(outer.vertices)])
    back, front = surface.front_back(v, f, np.array([0.3, -0.2, 0.0]))
    assert back == pytest.approx(0.25) and front == pytest.approx(0.75)
    # Through a corner the line crosses two triangles' shared edge: still one distance.
    assert surface.front_back(v, f, np.array([0.0, 0.0, 0.0])) == pytest.approx((0.25, 0.75))
    with pytest.raises(InputError, match="not inside"):
        surface.front_back(v, f, np.array([3.0, 0.0, 0.0]))

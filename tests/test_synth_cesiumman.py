"""Ground-truth sequences of the skinned CesiumMan glTF walker (pccodec.synth.gltf)."""
from __future__ import annotations

import numpy as np
import pytest

from pccodec.errors import InputError
from pccodec.motion.skeleton_io import read_skeleton_json
from pccodec.motion.skeleton_model import JOINT_INDEX
from pccodec.ply import read_ply
from pccodec.synth.checks import bone_length_spread, joint_surface_distances_m
from pccodec.synth.gltf import load_gltf
from pccodec.synth.makehuman import JOINT_POINTS, load_makehuman
from pccodec.synth.sequence import DEFAULT_GLB, MAKEHUMAN_DIR, make_sequence
from pccodec.synth.surface import front_back


@pytest.fixture(scope="module")
def walker(tmp_path_factory):
    return make_sequence("gltf", out_dir=tmp_path_factory.mktemp("cm"), frames=5, fps=5.0,
                         bits=9, density=2.0, seed=0, png=False)


def test_skin_reproduces_bind_pose_and_animates():
    ch = load_gltf(DEFAULT_GLB)
    assert len(ch.vertices) == 3273 and len(ch.skin_joints) == 19
    assert ch.duration == pytest.approx(2.0)
    bind = ch.global_matrices_rest()
    # The default node transforms are the bind pose: skinning moves no vertex relative to the
    # others (it may only apply the scene's z-up to y-up turn).
    a, b = ch.skin(bind), ch.vertices
    np.testing.assert_allclose(np.linalg.norm(a - a[0], axis=1),
                               np.linalg.norm(b - b[0], axis=1), atol=1e-4)
    moved = ch.skin(ch.global_matrices(0.5)) - ch.skin(ch.global_matrices(1.0))
    assert np.abs(moved).max() > 0.05


def test_joints_inside_and_bones_rigid(walker):
    d = joint_surface_distances_m(walker.ply_paths, walker.skeleton_path)
    head = JOINT_INDEX["Head"]
    assert np.delete(d, head, axis=1).max() < 0.06
    # Head is half way up the skull and toward its back, and the box head is big: 8 cm from
    # its skin, deeper than any other joint, but inside the head, between its front and back
    # and its sides at that height.
    assert 0.06 < d[:, head].max() < 0.1
    skel = read_skeleton_json(walker.skeleton_path)
    for ply, joints in zip(walker.ply_paths, skel.positions):
        pts = read_ply(ply).positions
        j = joints[head]
        ring = pts[np.abs(pts[:, 1] - j[1]) < 0.01 * skel.units_per_metre]
        assert np.all(ring[:, [0, 2]].min(axis=0) < j[[0, 2]])
        assert np.all(j[[0, 2]] < ring[:, [0, 2]].max(axis=0))
    # The neck bends between CShoulder (behind the neck's pivot) and the shoulders.
    assert bone_length_spread(walker.skeleton_path).max() < 0.015


def test_torso_joints_follow_the_makehuman_definitions():
    # Waist where the legs branch off (a few cm above the hip joints, not 21 cm), Spine
    # between Waist and CShoulder, Head half way up the skull.
    ch = load_gltf(DEFAULT_GLB)
    rest = ch.global_matrices_rest()
    j = ch.joints20(rest)
    hips = 0.5 * (j[JOINT_INDEX["LHip"], 1] + j[JOINT_INDEX["RHip"], 1])
    assert 0.0 < j[JOINT_INDEX["Waist"], 1] - hips < 0.08
    cs, sp, wa = (j[JOINT_INDEX[n], 1] for n in ("CShoulder", "Spine", "Waist"))
    assert 0.5 < (cs - sp) / (cs - wa) < 0.75
    skull_base = rest[ch.node("Skeleton_neck_joint_2")][1, 3]
    crown = ch.skin(rest)[:, 1].max()
    assert 0.4 < (j[JOINT_INDEX["Head"], 1] - skull_base) / (crown - skull_base) < 0.55


def test_torso_joints_lie_as_far_back_as_makehumans():
    # MakeHuman's torso joints lie toward the back, as a spine does; the rig's in the middle.
    # On a line from back to front through each (rest poses), CesiumMan's are moved to
    # MakeHuman's fractions of the way from the back skin.
    mh = load_makehuman(MAKEHUMAN_DIR)
    ch = load_gltf(DEFAULT_GLB)
    rest = ch.global_matrices_rest()
    j, verts = ch.joints20(rest), ch.skin(rest)
    for name in ("Head", "CShoulder", "Spine", "Waist"):
        back, front = front_back(mh.vertices, mh.faces, mh.point(JOINT_POINTS[name])[1])
        assert 0.2 < back / (back + front) < 0.35
        cm_back, cm_front = front_back(verts, ch.faces, j[JOINT_INDEX[name]])
        assert cm_back / (cm_back + cm_front) == pytest.approx(back / (back + front), abs=0.005)
    # Where the rig's own joint lies: half way through the body.
    b, f = front_back(verts, ch.faces, rest[ch.node("Skeleton_torso_joint_2")][:3, 3])
    assert 0.45 < b / (b + f) < 0.6


def test_limb_ends_are_where_makehumans_are():
    # No joint of this rig is at the knuckles or the ball of the foot: Hand and Foot are put
    # as far along the hand and the foot as MakeHuman's are (0.544 of wrist to fingertip,
    # 0.709 of ankle to toe tip), on the hand and on the sole; not at the hand's centroid or
    # the forefoot's mid-foot hinge.
    ch = load_gltf(DEFAULT_GLB)
    rest = ch.global_matrices_rest()
    j = ch.joints20(rest)
    verts = ch.skin(rest)
    for side, wrist in (("L", "Skeleton_arm_joint_L__2_"), ("R", "Skeleton_arm_joint_R__3_")):
        w = rest[ch.node(wrist)][:3, 3]
        hand = j[JOINT_INDEX[side + "Hand"]]
        outward = verts[(verts[:, 0] - w[0]) * np.sign(w[0]) > 0]   # the hand's vertices
        tip = outward[np.argmax(np.linalg.norm(outward - w, axis=1))]
        along = (hand - w) @ (tip - w) / np.linalg.norm(tip - w) ** 2
        assert 0.5 < along < 0.6
        assert np.linalg.norm(outward - hand, axis=1).min() < 0.03
    for side in "LR":
        ankle, foot = j[JOINT_INDEX[side + "Ankle"]], j[JOINT_INDEX[side + "Foot"]]
        toes = verts[np.abs(verts[:, 0] - ankle[0]) < 0.08]
        toes = toes[toes[:, 1] < 0.1]
        heel, toe = toes[:, 2].min(), toes[:, 2].max()
        assert 0.7 < (foot[2] - heel) / (toe - heel) < 0.85      # MakeHuman's: 0.77
        assert foot[1] < 0.04 and abs(foot[0] - ankle[0]) < 0.03


def test_texture_colours_are_used(walker):
    col = read_ply(walker.ply_paths[0]).colours
    # CesiumMan is white with blue and green patterns: many distinct colours, not one.
    assert len(np.unique(col, axis=0)) > 100
    blue = (col[:, 2] > col[:, 0] + 60)
    green = (col[:, 1] > col[:, 2] + 40)
    assert blue.mean() > 0.02 and green.mean() > 0.02


def test_walks_in_place_y_up(walker):
    skel = read_skeleton_json(walker.skeleton_path)
    p = skel.positions / skel.units_per_metre
    assert np.all(p[:, 9, 1] > p[:, 11, 1]) and np.all(p[:, 11, 1] > p[:, 14, 1])
    assert np.ptp(p[:, 11, [0, 2]], axis=0).max() < 0.1
    # Its standing (rest-pose) height is recorded: errors are scaled to a 1.75 m body with it.
    assert 1.45 < skel.extra["body_height_m"] < 1.55
    # Legs swing: the ankles swap places along the walking axis during the cycle.
    ahead = p[:, 14, 2] - p[:, 18, 2]
    assert ahead.max() > 0.1 and ahead.min() < -0.1


def test_bad_glb_raises_input_error(tmp_path):
    p = tmp_path / "bad.glb"
    p.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(InputError):
        load_gltf(p)
    with pytest.raises(InputError, match="no such"):
        load_gltf(tmp_path / "missing.glb")

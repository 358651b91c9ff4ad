"""End-to-end skeleton extraction on small synthetic bodies, its robustness, and loot frames."""
import numpy as np
import pytest

from pccodec.datasets import loot_frame
from pccodec.errors import InputError
from pccodec.motion.skeleton_model import COMPONENTS, JOINT_INDEX, bone_lengths
from pccodec.skeleton import FrameExtractor, extract_skeletons, extract_stages
from pccodec.skeleton.capsule_body import sample_body, walk_pose
from pccodec.skeleton import metrics

J = JOINT_INDEX


def walk_frames(n, drop=None, seed=0):
    rng = np.random.default_rng(seed)
    gt = np.stack([walk_pose(0.35 * k) for k in range(n)])
    frames = [sample_body(g, 0.012, rng, drop=drop.get(k, ()) if drop else ()) for k, g in
              enumerate(gt)]
    return frames, gt


@pytest.fixture(scope="module")
def walk():
    return walk_frames(6)


@pytest.fixture(scope="module")
def walk_stages(walk):
    return extract_stages(walk[0], up_axis="y")


def test_twenty_joints_in_input_coordinates(walk, walk_stages):
    frames, gt = walk
    for stage in (walk_stages.initial, walk_stages.matched, walk_stages.adjusted):
        assert stage.shape == (len(frames), 20, 3) and np.all(np.isfinite(stage))
    # Metres in, metres out: the body drifts forward and the skeleton follows it.
    err = metrics.joint_error(walk_stages.adjusted, gt)
    assert err.mean() < 0.08, err.mean(axis=0)
    assert walk_stages.warnings == []


def test_left_is_left(walk, walk_stages):
    # The capsule body faces +z, so its left side is +x.
    x = walk_stages.adjusted
    for comp in ("LArm", "LLeg"):
        idx = list(COMPONENTS[comp])
        ridx = list(COMPONENTS["R" + comp[1:]])
        assert np.all(x[:, idx, 0].mean(axis=1) > x[:, ridx, 0].mean(axis=1))
    assert metrics.lr_swaps(x, walk[1]) == 0


def test_up_axis_and_rotation_do_not_matter(walk):
    # The same body lying along z (z up) gives the same skeleton, rotated.
    frames, gt = walk
    rot = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # y -> z
    a = extract_stages(frames[:3], up_axis="y").matched
    b = extract_stages([f @ rot.T for f in frames[:3]], up_axis="z").matched
    assert np.abs(b - a @ rot.T).max() < 1e-6
    auto = extract_stages([f @ rot.T for f in frames[:3]], up_axis=None).matched
    assert np.abs(auto - a @ rot.T).max() < 1e-6


def test_adjustment_steadies_the_skeleton(walk, walk_stages):
    init, adj = walk_stages.initial, walk_stages.adjusted
    assert metrics.jitter(adj) < 0.5 * metrics.jitter(init)
    assert np.median(metrics.bone_spread(adj)) < np.median(metrics.bone_spread(init))
    assert metrics.joint_error(adj, walk[1]).mean() <= metrics.joint_error(init, walk[1]).mean()


def test_missing_arm_gives_skeleton_and_warning():
    frames, gt = walk_frames(4, drop={2: ("LArm",)})
    seq, warns = extract_skeletons(frames, units_per_metre=1.0, up_axis="y")
    assert seq.positions.shape == (4, 20, 3) and np.all(np.isfinite(seq.positions))
    assert any(w.startswith("frame 2:") and "limb" in w for w in warns)
    # The missing arm is tracked from frame 1 (with no points of its own to fit, it keeps
    # frame 1's pose) and stays beside the body.
    assert "frame 2: LArm tracked from frame 1, the nearest that shows it" in warns
    arm = list(COMPONENTS["LArm"])
    assert np.linalg.norm(seq.positions[2, arm] - gt[2, arm], axis=-1).mean() < 0.15


def test_arm_missing_from_the_start_is_tracked_back_from_its_first_frame():
    frames, gt = walk_frames(4, drop={0: ("LArm",)})
    st = extract_stages(frames, up_axis="y")
    assert "frame 0: LArm tracked from frame 1, the nearest that shows it" in st.warnings
    arm = list(COMPONENTS["LArm"])
    # Nearer the truth than frame 0's own guess (an arm hanging from its shoulder).
    guess_err = np.linalg.norm(st.initial[0, arm] - gt[0, arm], axis=-1).mean()
    err = np.linalg.norm(st.matched[0, arm] - gt[0, arm], axis=-1).mean()
    assert err < 0.15 and err < guess_err


def test_sequence_whose_first_feet_point_backwards_is_read_again():
    # Frames 0-1 have their feet turned round (toes behind the ankles), so they read the
    # body as facing -z, and the frames after them would follow; most frames' feet say +z.
    rng = np.random.default_rng(1)
    gt = np.stack([walk_pose(0.35 * k) for k in range(6)])
    posed = gt.copy()
    for t in (0, 1):
        for s in "LR":
            a, f = J[s + "Ankle"], J[s + "Foot"]
            posed[t, f, 2] = 2 * posed[t, a, 2] - posed[t, f, 2]
    frames = [sample_body(g, 0.012, rng) for g in posed]
    st = extract_stages(frames, up_axis="y")
    assert any(w.startswith("facing: the first frames' feet read it backwards") for w in st.warnings)
    x = st.adjusted
    for comp in ("LArm", "LLeg"):
        idx, ridx = list(COMPONENTS[comp]), list(COMPONENTS["R" + comp[1:]])
        assert np.all(x[:, idx, 0].mean(axis=1) > x[:, ridx, 0].mean(axis=1))


def test_crossed_arms_keep_their_sides():
    # Forearms crossed in front of the chest (apart, at two heights): each hand is on the
    # other side of the body, but each arm joins the trunk at its own shoulder.
    h = 1.75
    j = walk_pose(0.0)
    for s, sign, wrist_y in (("L", 1.0, 0.74), ("R", -1.0, 0.64)):
        j[J[s + "Elbow"]] = np.array([0.13 * sign, 0.70, 0.15]) * h
        j[J[s + "Wrist"]] = np.array([-0.03 * sign, wrist_y, 0.26]) * h
        j[J[s + "Hand"]] = np.array([-0.07 * sign, wrist_y, 0.28]) * h
    frame = sample_body(j, 0.012, np.random.default_rng(2))
    st = extract_stages([frame, frame], up_axis="y")
    x = st.initial[0]
    for s in "LR":
        assert np.linalg.norm(x[J[s + "Hand"]] - j[J[s + "Hand"]]) < 0.08, s
        assert np.linalg.norm(x[J[s + "Shoulder"]] - j[J[s + "Shoulder"]]) < 0.08, s


def test_frames_swapped_in_time_give_warning():
    frames, gt = walk_frames(8)
    frames[4], frames[5] = frames[5], frames[4]
    seq, warns = extract_skeletons(frames, units_per_metre=1.0, up_axis="y")
    assert len(seq) == 8
    assert any("swapped in time" in w for w in warns)


def test_units_per_metre_default_warns(walk):
    seq, warns = extract_skeletons(walk[0][:2], up_axis="y")
    assert abs(seq.units_per_metre - 1.0) < 0.1     # a 1.75 m body given in metres
    assert any("units_per_metre" in w for w in warns)


@pytest.mark.parametrize("bad", [np.zeros((10, 3)), np.full((500, 3), np.nan),
                                 np.zeros((500, 2)), "not points"])
def test_bad_input_is_an_input_error(bad):
    with pytest.raises(InputError):
        FrameExtractor("y").push(bad)


def test_degenerate_shapes_do_not_raise():
    rng = np.random.default_rng(3)
    # A ball and a flat sheet are not bodies: a skeleton and warnings, no exception.
    ball = rng.normal(size=(3000, 3))
    sheet = np.c_[rng.random(3000), rng.random(3000) * 2, np.zeros(3000)]
    seq, warns = extract_skeletons([ball, sheet, ball], units_per_metre=1.0, up_axis="y")
    assert np.all(np.isfinite(seq.positions)) and warns
    with pytest.raises(InputError):
        extract_skeletons([ball], up_axis="w")


def test_bad_up_axis_and_empty_sequence():
    with pytest.raises(InputError):
        extract_skeletons([], up_axis="y")


def test_loot_frames_joints_inside_body():
    paths = [loot_frame(i) for i in (1, 2, 3)]
    if any(p is None for p in paths):
        pytest.skip("shared loot frames not available")
    from pccodec.ply import read_ply
    clouds = [read_ply(p).positions for p in paths]
    seq, warns = extract_skeletons(clouds, units_per_metre=1 / 0.0018, up_axis="y")
    cm = 0.18   # cm per voxel
    # Every joint inside the body: within 5 cm of the nearest point, and the thick parts'
    # joints (moved toward the surface, pccodec.skeleton.initial.onto_body) still inside the
    # body's cross-section at their height.
    torso = [J[n] for n in ("CShoulder", "Spine", "Waist", "LHip", "RHip", "LKnee", "RKnee",
                            "Head")]
    for t in range(3):
        d = metrics.distance_to_points(seq.positions[t], clouds[t]) * cm
        assert d.max() <= 5.0, d
        for j in torso:
            assert metrics.inside_slice(seq.positions[t, j], clouds[t], half=10, reach=140)
    # Long bones (bone b ends at joint b + 1) stay within 10 % over three frames; the
    # 30-frame figure for every bone is in tools/bench_skeleton.py --loot 1:31.
    long_bones = [J[n] - 1 for n in ("LElbow", "LWrist", "RElbow", "RWrist",
                                     "LKnee", "LAnkle", "RKnee", "RAnkle")]
    assert metrics.bone_spread(seq.positions)[long_bones].max() <= 0.10
    # Standing, facing +z: head above the waist above the feet; left hand on +x.
    p = seq.positions
    assert np.all(p[:, J["Head"], 1] > p[:, J["Waist"], 1])
    assert np.all(p[:, J["Waist"], 1] > p[:, J["LFoot"], 1])
    assert np.all(p[:, J["LHand"], 0] > p[:, J["RHand"], 0])
    assert bone_lengths(p).min() > 0


def test_tilted_capture_still_works(walk):
    # A capture tilted 12 degrees about x, with up given as the tilted axis.
    frames, gt = walk
    a = np.radians(12)
    rot = np.array([[1.0, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    fx = FrameExtractor(None)
    joints = np.stack([fx.push(f @ rot.T)[0] for f in frames[:3]])
    assert metrics.joint_error(joints, gt[:3] @ rot.T).mean() < 0.08


def test_a_forward_jump_is_read_facing_forward(tmp_path):
    # CMU 13_13: in flight the feet point down, and toe and heel are a guess there; the
    # sequence's facing is voted by the flat feet of take-off and landing (read backwards,
    # every limb pair was swapped: 14 swaps).
    from pccodec.datasets import REPO_ROOT
    from pccodec.motion.skeleton_io import read_skeleton_json
    from pccodec.ply import read_ply
    from pccodec.synth.sequence import make_sequence

    s = make_sequence(out_dir=tmp_path, bvh=REPO_ROOT / "assets" / "cmu-mocap"
                      / "13_13_jump_excerpt.bvh", frames=7, fps=12.0, start=0.0, bits=8,
                      density=2.0, fixed_sampling=True, png=False)
    gt = read_skeleton_json(s.skeleton_path)
    st = extract_stages([read_ply(p).positions for p in s.ply_paths])
    assert metrics.lr_swaps(st.adjusted, gt.positions) == 0
    assert not any("read again facing" in w for w in st.warnings)

"""End-to-end skeleton extraction on small synthetic bodies, its robustness, and loot frames."""
import numpy as np
import pytest

from pccodec.datasets import loot_frame
from pccodec.errors import InputError
from pccodec.motion.skeleton_model import COMPONENTS, JOINT_INDEX, bone_lengths
from pccodec.skeleton import FrameExtractor, extract_skeletons, extract_stages
from pccodec.skeleton.capsule_body import sample_body, walk_pose
from pccodec.skeleton import metrics
from pccodec.skeleton.extract import CARRY_FRAMES, _carry_over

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
    # The missing arm is carried from frame 1 and stays beside the body.
    arm = list(COMPONENTS["LArm"])
    assert np.linalg.norm(seq.positions[2, arm] - gt[2, arm], axis=-1).mean() < 0.15


def test_arm_missing_from_the_start_takes_its_first_seen_pose():
    frames, gt = walk_frames(4, drop={0: ("LArm",)})
    st = extract_stages(frames, up_axis="y")
    assert "frame 0: LArm posed as in frame 1, the first that shows it" in st.warnings
    arm, cs = list(COMPONENTS["LArm"]), J["CShoulder"]
    # Frame 0 holds frame 1's arm relative to CShoulder, not the standing template's.
    assert np.allclose(st.matched[0, arm] - st.matched[0, cs],
                       st.matched[1, arm] - st.matched[1, cs])
    assert np.linalg.norm(st.matched[0, arm] - gt[0, arm], axis=-1).mean() < 0.15
    template_err = np.linalg.norm(st.initial[0, arm] - gt[0, arm], axis=-1).mean()
    assert np.linalg.norm(st.matched[0, arm] - gt[0, arm], axis=-1).mean() < template_err


def test_arm_unseen_for_long_takes_the_frames_own_guess():
    # Unseen from frame 2 on: frames 2 .. 1 + CARRY_FRAMES carry frame 1's arm (relative to
    # CShoulder), later frames keep their own guess; nothing else moves.
    n = CARRY_FRAMES + 4
    own = np.stack([walk_pose(0.35 * k) for k in range(n)])
    every = {"LArm", "RArm", "LLeg", "RLeg"}
    found = [every, every] + [every - {"LArm"}] * (n - 2)
    out = _carry_over(own, found)
    arm, cs = list(COMPONENTS["LArm"]), J["CShoulder"]
    for t in range(2, 2 + CARRY_FRAMES):
        assert np.allclose(out[t, arm] - out[t, cs], own[1, arm] - own[1, cs]), t
    for t in range(2 + CARRY_FRAMES, n):
        assert np.array_equal(out[t, arm], own[t, arm]), t
    rest = [k for k in range(20) if k not in arm]
    assert np.array_equal(out[:, rest], own[:, rest])
    assert not np.allclose(own[2 + CARRY_FRAMES, arm] - own[2 + CARRY_FRAMES, cs],
                           own[1, arm] - own[1, cs])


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

"""The skeleton's self-check, the up direction chosen among hypotheses, strange frames, and
the encoder's guard against a skeleton worse than no deformation."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pccodec.motion.skeleton_model import JOINT_INDEX
from pccodec.skeleton import extract_skeletons, extract_stages
from pccodec.skeleton import selfcheck
from pccodec.skeleton.capsule_body import sample_body, walk_pose
from pccodec.skeleton.extract import choose_up, up_hypotheses

J = JOINT_INDEX


def walk_frames(n, seed=0):
    rng = np.random.default_rng(seed)
    gt = np.stack([walk_pose(0.35 * k) for k in range(n)])
    return [sample_body(g, 0.012, rng) for g in gt], gt


@pytest.fixture(scope="module")
def walk():
    return walk_frames(4)


def test_the_true_skeleton_scores_well_and_a_flipped_one_poorly(walk):
    frames, gt = walk
    h = 1.75
    good = selfcheck.frame_score(frames[0], gt[0], height=h)
    # Upside down about the body's centre: feet where the head is.
    c = gt[0].mean(axis=0)
    flipped = (gt[0] - c) * np.array([1.0, -1.0, 1.0]) + c
    bad = selfcheck.frame_score(frames[0], flipped, height=h)
    assert good.score > selfcheck.POOR > bad.score
    assert good.coverage > 0.7 and good.inside == 1.0
    # Legs read as arms and arms as legs: the proportions say so.
    swapped = gt[0].copy()
    for a, b in (("LShoulder", "LHip"), ("LElbow", "LKnee"), ("LWrist", "LAnkle"),
                 ("RShoulder", "RHip"), ("RElbow", "RKnee"), ("RWrist", "RAnkle")):
        swapped[[J[a], J[b]]] = swapped[[J[b], J[a]]]
    assert selfcheck.frame_score(frames[0], swapped, height=h).proportions < good.proportions


def test_steadiness_falls_when_bones_stretch(walk):
    gt = walk[1]
    stretched = gt.copy()
    stretched[1, J["LWrist"]] += [0.0, -0.15, 0.0]
    assert selfcheck.steadiness(gt) > 0.99 > selfcheck.steadiness(stretched)


def test_up_is_found_for_a_body_upside_down_and_in_any_rotation(walk):
    frames, gt = walk
    for seed in (3, 4):
        rot = Rotation.random(random_state=seed).as_matrix()
        turned = [f @ rot.T for f in frames]
        up, scored = choose_up(turned)
        assert up @ (rot @ [0.0, 1.0, 0.0]) > 0.95
        assert len(scored) <= len(up_hypotheses(turned))
    # Upside down: the first frame's guess points at the feet, its opposite wins.
    flip = np.diag([1.0, -1.0, -1.0])
    st = extract_stages([f @ flip.T for f in frames])
    assert st.up @ [0.0, -1.0, 0.0] > 0.95
    err = np.linalg.norm(st.adjusted - gt @ flip.T, axis=-1).mean()
    assert err < 0.08
    assert st.adjusted[:, J["Head"], 1].mean() < st.adjusted[:, J["LFoot"], 1].mean()


def test_a_rotated_sequence_gives_the_rotated_skeleton(walk):
    frames, _ = walk
    rot = Rotation.random(random_state=11).as_matrix()
    a = extract_stages(frames).adjusted
    b = extract_stages([f @ rot.T for f in frames]).adjusted
    assert np.linalg.norm(b - a @ rot.T, axis=-1).mean() < 0.02


def test_frames_with_no_person_are_flagged_and_nothing_crashes(walk):
    frames, _ = walk
    rng = np.random.default_rng(5)
    box = rng.uniform([-0.3, 0.0, -0.2], [0.3, 1.0, 0.2], size=(6000, 3))
    sphere = rng.normal(size=(6000, 3))
    sphere = 0.4 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True) + [0, 0.9, 0]
    two = np.vstack([frames[2], frames[2] + [0.8, 0.0, 0.0]])
    seq, warns = extract_skeletons([frames[0], box, sphere, two, frames[3]],
                                   units_per_metre=1.0)
    assert seq.positions.shape == (5, 20, 3) and np.all(np.isfinite(seq.positions))
    scores = seq.extra["self_check"]
    line = [w for w in warns if w.startswith("skeleton self-check:")]
    assert len(line) == 1
    assert min(scores[1], scores[2]) < selfcheck.POOR <= min(scores[0], scores[4])
    assert "unusable" in line[0] or all(s >= selfcheck.UNUSABLE for s in scores)
    # The encoder is handed those frames as ones to code without skeletal deformation.
    from types import SimpleNamespace

    from pccodec.api import _skeleton_joints
    from pccodec.voxelize import Grid
    clouds = [SimpleNamespace(positions=f) for f in (frames[0], box, sphere, two, frames[3])]
    _, still = _skeleton_joints(None, clouds, Grid((-2.0, -2.0, -2.0), 0.01, 10, "test"), [],
                                None)
    assert still == [i for i, s in enumerate(scores) if s < selfcheck.UNUSABLE]


def test_poor_frames_warning_names_the_worst():
    assert selfcheck.poor_frames_warning([0.7, 0.8]) is None
    w = selfcheck.poor_frames_warning([0.7, 0.2, 0.5], ["a", "b", "c"])
    assert w.startswith("skeleton self-check: 2 of 3 frames poor") and "1 unusable" in w
    assert w.index("b 0.20") < w.index("c 0.50")


def test_encoder_does_not_pay_for_a_skeleton_worse_than_none():
    # A body that does not move, given a target skeleton bent out of shape: the motion that
    # skeleton asks for predicts worse than leaving the reference as it is.
    from pccodec.motion.motion_estimation import (estimate_motion, quantise_skeleton,
                                                  residual_count, target_codes)
    from pccodec.motion.skinning_common import identity_transforms
    from pccodec.sequence_common import ReferencePredictor
    from pccodec.sequence_encoder import _no_worse_than_still

    depth = 8
    rng = np.random.default_rng(2)
    joints = walk_pose(0.0) / 1.75 * 200 + [128, 20, 128]
    vox = np.unique(np.round(sample_body(joints, 1.0, rng)).astype(np.int64), axis=0)
    kj = quantise_skeleton(joints, depth)
    ref = ReferencePredictor(vox, None, kj, depth)
    bad = joints.copy()
    bad[J["LKnee"]] += [40, 0, 0]
    bad[J["RElbow"]] += [0, -30, 20]
    motion = estimate_motion(vox, kj, vox, bad, depth, refine=False)
    codes = target_codes(vox, depth)
    assert residual_count(ref.predict(motion)[0], codes) > 0
    kept = _no_worse_than_still(ref, motion, vox, depth, None)
    assert residual_count(ref.predict(kept)[0], codes) <= residual_count(
        ref.predict(identity_transforms())[0], codes)


def test_frames_flagged_unusable_are_coded_without_their_skeleton():
    # Frame 1's joints are not numbers at all: flagged unusable, the encoder never asks them
    # for its motion (it codes the frame from the reference undeformed or moved by the
    # reference's own skeleton); not flagged, it does, and says the skeleton is bad.
    import io

    from pccodec.errors import InputError
    from pccodec.sequence_encoder import EncoderOptions, SequenceEncoder
    from pccodec.voxelize import Grid

    depth = 8
    rng = np.random.default_rng(3)
    joints = walk_pose(0.0) / 1.75 * 200 + [128, 20, 128]
    vox = np.unique(np.round(sample_body(joints, 1.0, rng)).astype(np.int64), axis=0)

    def joints_fn(i):
        return np.full((20, 3), np.nan) if i == 1 else joints

    def code(still):
        out = io.BytesIO()
        enc = SequenceEncoder(out, Grid((0.0, 0.0, 0.0), 1.0, depth, "test"), 3, (30, 1), False,
                              EncoderOptions(reference="key"), joints_fn, still_frames=still)
        for _ in range(3):
            enc.add_frame(vox, None)
        enc.close()
        return out.getvalue()

    assert len(code({1})) > 0
    with pytest.raises(InputError, match="finite"):
        code(())

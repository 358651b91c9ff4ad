"""Limbs not seen, tracked from the frames that saw them (pccodec.skeleton.tracking)."""
import numpy as np
import pytest

from pccodec.motion.skeleton_model import COMPONENTS
from pccodec.skeleton.capsule_body import sample_body, walk_pose
from pccodec.skeleton.tracking import Pose, fit_limb, limb_model, track_limbs
from scipy.spatial import cKDTree

ARM = list(COMPONENTS["LArm"])
EVERY = {"LArm", "RArm", "LLeg", "RLeg"}


def hanging(joints):
    """The joints with the left arm hanging straight down from its shoulder: a wrong guess."""
    out = joints.copy()
    for k, r in zip(ARM[1:], (0.15, 0.285, 0.345)):
        out[k] = joints[ARM[0]] - np.array([0.0, r, 0.0])
    return out


@pytest.fixture(scope="module")
def walk():
    # A body 1 high (the tracker works in body heights), swinging its arms 0.35 rad each way.
    rng = np.random.default_rng(3)
    truth = np.stack([walk_pose(0.35 * k, height=1.0) for k in range(8)])
    return [sample_body(j, 0.008, rng) for j in truth], truth


def arm_error(joints, truth):
    return np.linalg.norm(joints[..., ARM[1:], :] - truth[..., ARM[1:], :], axis=-1)


def held(truth, source, frames):
    """The left arm of frame `source` at the shoulders of `frames`."""
    out = truth[frames].copy()
    out[:, ARM] = truth[source, ARM] - truth[source, ARM[0]] + truth[frames, ARM[0]][:, None]
    return out


def test_fit_follows_a_turned_arm(walk):
    points, truth = walk
    model = limb_model(points[0], truth[0], "LArm")
    assert len(model.upper) > 50 and len(model.lower) > 50
    # Frame 4's arm has swung 0.35 rad from frame 0's: starting from frame 0's pose at frame
    # 4's shoulder, the fit lands on it.
    start = Pose(truth[4, ARM[0]].copy(), np.eye(3), np.eye(3))
    pose, joints, fit = fit_limb(cKDTree(points[4]), model, start)
    assert arm_error(held(truth, 0, [4])[0], truth[4]).max() > 0.1
    assert np.linalg.norm(joints - truth[4, ARM], axis=-1).max() < 0.02
    assert fit > 0.9
    # The pose says the same: the model's joints turned by it.
    assert np.allclose(pose.root + pose.upper @ (model.joints[1] - model.joints[0]), joints[1])


def test_unseen_arm_is_tracked_not_held(walk):
    points, truth = walk
    found = [EVERY] * 2 + [EVERY - {"LArm"}] * 6
    guess = truth.copy()
    guess[2:] = [hanging(j) for j in truth[2:]]
    out, seen, warns = track_limbs(points, guess, found)
    assert arm_error(out[2:], truth[2:]).max() < 0.03
    assert arm_error(guess[2:], truth[2:]).max() > 0.1
    # Held at frame 1's pose, the swinging arm would be off by more.
    assert arm_error(held(truth, 1, list(range(2, 8))), truth[2:]).max() > 0.05
    # The shoulder may move a little (the fit's root is free); no other joint moves.
    assert np.linalg.norm(out[2:, ARM[0]] - truth[2:, ARM[0]], axis=-1).max() < 0.02
    others = [k for k in range(20) if k not in ARM]
    assert np.array_equal(out[:, others], guess[:, others])
    assert seen == [set(f) for f in found]
    assert warns == ["frames 2-7: LArm tracked from frame 1, the nearest that shows it"]


def test_arm_unseen_at_the_start_is_tracked_backwards(walk):
    points, truth = walk
    found = [EVERY - {"LArm"}] * 3 + [EVERY] * 5
    guess = truth.copy()
    guess[:3] = [hanging(j) for j in truth[:3]]
    out, _, warns = track_limbs(points, guess, found)
    assert arm_error(out[:3], truth[:3]).max() < 0.03
    assert warns == ["frames 0-2: LArm tracked from frame 3, the nearest that shows it"]


def test_found_arm_that_the_track_contradicts_is_replaced(walk):
    points, truth = walk
    wrong = truth.copy()
    wrong[4] = hanging(truth[4])      # frame 4 took the wrong branch for its left arm
    out, seen, warns = track_limbs(points, wrong, [EVERY] * 8)
    assert "LArm" not in seen[4] and all("LArm" in s for t, s in enumerate(seen) if t != 4)
    assert arm_error(out[4], truth[4]).max() < 0.03
    assert np.array_equal(np.delete(out, 4, axis=0), np.delete(truth, 4, axis=0))
    assert warns[0].startswith("frame 4: LArm found, but its track")
    assert "frame 4: LArm tracked from frame 3, the nearest that shows it" in warns


def test_a_limb_never_seen_keeps_the_frames_guess(walk):
    points, truth = walk
    guess = np.stack([hanging(j) for j in truth])
    out, _, warns = track_limbs(points, guess, [EVERY - {"LArm"}] * 8)
    assert np.array_equal(out, guess) and warns == []

"""BVH parsing and forward kinematics (pccodec.synth.bvh) on small hand-written clips."""
from __future__ import annotations

import numpy as np
import pytest

from pccodec.errors import InputError
from pccodec.synth.bvh import busiest_start, read_bvh, sample_clip

TWO_BONES = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 2 0 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.5
0 0 0  0 0 0   0 0 0
4 0 0  0 0 0  90 0 0
8 0 0 90 0 0  90 0 0
"""


@pytest.fixture
def clip(tmp_path):
    p = tmp_path / "two.bvh"
    p.write_text(TWO_BONES)
    return read_bvh(p)


def test_hierarchy_and_rest_pose(clip):
    assert clip.names == ("Hips", "Arm", "Arm_End")
    assert clip.parents == (-1, 0, 1)
    np.testing.assert_allclose(clip.rest_positions(), [[0, 0, 0], [1, 0, 0], [3, 0, 0]])
    assert clip.duration == pytest.approx(1.0)


def test_forward_kinematics_composes_rotations(clip):
    rot, pos = sample_clip(clip, np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [1, 0, 0], [3, 0, 0]], atol=1e-12)
    # Frame 1: root moved to x=4, the arm turned 90° about z: its end points up.
    np.testing.assert_allclose(pos[1], [[4, 0, 0], [5, 0, 0], [5, 2, 0]], atol=1e-12)
    # Frame 2: the root turns too, carrying the arm; 180° in total for the end segment.
    np.testing.assert_allclose(pos[2], [[8, 0, 0], [8, 1, 0], [6, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(rot[2, 1] @ [1, 0, 0], [-1, 0, 0], atol=1e-12)


def test_resampling_interpolates_between_frames(clip):
    _, pos = sample_clip(clip, np.array([0.25]))
    # Halfway: root at x=2 (lerp), arm at 45° (slerp), so the end is on the 45° diagonal.
    np.testing.assert_allclose(pos[0, 0], [2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pos[0, 2], [3 + 2 * np.sqrt(0.5), 2 * np.sqrt(0.5), 0], atol=1e-12)


def test_times_outside_clip_rejected(clip):
    with pytest.raises(InputError, match="lasts"):
        sample_clip(clip, np.array([1.5]))


def test_busiest_start_finds_the_moving_part(tmp_path):
    # Root stands still for 1 s, then moves 1 unit per frame.
    rows = [f"{max(0, k - 10)} 0 0 0 0 0 0 0 0" for k in range(20)]
    text = TWO_BONES.split("MOTION")[0] + "MOTION\nFrames: 20\nFrame Time: 0.1\n" + "\n".join(rows)
    p = tmp_path / "walk.bvh"
    p.write_text(text)
    assert busiest_start(read_bvh(p), 0.5) >= 0.9


@pytest.mark.parametrize("text, message", [
    ("hello", "not a BVH"),
    (TWO_BONES.replace("Zrotation Yrotation Xrotation\n    End", "Zrotation Yrotation Qrotation\n"
                       "    End"), "unknown channel"),
    (TWO_BONES.replace("Frames: 3", "Frames: 4"), "truncated"),
    (TWO_BONES.replace("8 0 0 90", "8 0 0 nan"), "NaN"),
    (TWO_BONES.replace("Frame Time: 0.5", "Frame Time: 0"), "frame time"),
    (TWO_BONES[:60], "ends early"),
])
def test_malformed_bvh_raises_input_error(tmp_path, text, message):
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(InputError, match=message):
        read_bvh(p)

"""How well a skeleton explains the points it came from, without ground truth (encoder side).

A frame's score multiplies three checks, each in [0, 1], all in the frame's normalised units
(body height 1):

- coverage: the fraction of the points within `reach` of a bone or of the trunk's sides
  (the capsules of the 20-joint body); a skeleton upside down, or one that missed a limb,
  leaves part of the cloud unexplained;
- inside: the fraction of joints within NEAR of a point or surrounded by the body's
  cross-section at their height (a joint off the body is wrong; one deep in the trunk is not);
- proportions: exp(-mean |log(length / standard length)|) over the long bones, against the
  standing template scaled to the skeleton's own size (legs read as arms, or an arm as long
  as the trunk, cost here).

A frame scoring below `POOR` is reported; below `UNUSABLE`, or with too few points, no
person-like shape was found there and the encoder codes it without skeletal deformation.
The thresholds were set on the tuned clips of docs/skeleton-extraction.md (§ Self-check).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..motion.skeleton_model import JOINT_INDEX as J
from ..motion.skeleton_model import PARENTS
from .metrics import inside_slice

POOR = 0.55          # a frame below this is reported as poor
UNUSABLE = 0.3       # below this no person-like shape was found
REACH = 0.06         # a point within this of a capsule's axis is explained (10 cm at 1.75 m)
NEAR = 0.035         # a joint within this of a point is on the body

# The capsules: every bone, and the trunk's sides (shoulder to hip), which a bone-only
# skeleton leaves unexplained on a broad torso.
_SEGMENTS = np.array([(p, j) for j, p in enumerate(PARENTS) if p >= 0]
                     + [(J["LShoulder"], J["LHip"]), (J["RShoulder"], J["RHip"]),
                        (J["LShoulder"], J["RHip"]), (J["RShoulder"], J["LHip"])])
# Long bones whose proportions are checked: (parent, child).
_LONG = np.array([(J[a], J[b]) for a, b in (
    ("LShoulder", "LElbow"), ("LElbow", "LWrist"), ("RShoulder", "RElbow"),
    ("RElbow", "RWrist"), ("LHip", "LKnee"), ("LKnee", "LAnkle"), ("RHip", "RKnee"),
    ("RKnee", "RAnkle"), ("CShoulder", "Waist"), ("LShoulder", "RShoulder"),
    ("CShoulder", "Head"))])


@dataclass
class FrameScore:
    """One frame's self-check; `score` is the product of the three parts."""

    coverage: float
    inside: float
    proportions: float

    @property
    def score(self) -> float:
        return self.coverage * self.inside * self.proportions


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point (N×3) to its nearest segment a[k]–b[k] (K×3 each)."""
    ab = b - a
    den = np.maximum(np.einsum("kd,kd->k", ab, ab), 1e-12)
    best = np.full(len(q), np.inf)
    for k in range(len(a)):
        t = np.clip((q - a[k]) @ ab[k] / den[k], 0.0, 1.0)
        d = np.einsum("nd,nd->n", *(2 * [q - a[k] - t[:, None] * ab[k]]))
        np.minimum(best, d, out=best)
    return np.sqrt(best)


def _standard_lengths() -> np.ndarray:
    from .initial import template

    t = template(np.array([0.0, 0.0, 1.0]))
    return np.linalg.norm(t[_LONG[:, 1]] - t[_LONG[:, 0]], axis=1)


_STANDARD = _standard_lengths()


def frame_score(q: np.ndarray, joints: np.ndarray, kd: cKDTree | None = None,
                height: float = 1.0) -> FrameScore:
    """Self-check of `joints` (20×3) against the points `q` (N×3, a downsampled frame); both
    in units where the body is `height` tall."""
    q = np.asarray(q, dtype=np.float64) / height
    j = np.asarray(joints, dtype=np.float64) / height
    if not np.all(np.isfinite(j)) or len(q) == 0:
        return FrameScore(0.0, 0.0, 0.0)
    sub = q[:: max(1, len(q) // 4000)]
    cov = float(np.mean(_segment_distance(sub, j[_SEGMENTS[:, 0]], j[_SEGMENTS[:, 1]])
                        < REACH))
    kd = kd if kd is not None and height == 1.0 else cKDTree(q)
    near = kd.query(j)[0] < NEAR
    inside = float(np.mean([near[k] or inside_slice(j[k], q) for k in range(len(j))]))
    lengths = np.linalg.norm(j[_LONG[:, 1]] - j[_LONG[:, 0]], axis=1)
    # The skeleton's own size (a crouching body is not shorter): the ratio's median.
    ratio = np.maximum(lengths, 1e-6) / _STANDARD
    dev = np.abs(np.log(ratio / np.median(ratio)))
    return FrameScore(cov, inside, float(np.exp(-np.mean(np.minimum(dev, 2.0)))))


def steadiness(joints: np.ndarray) -> float:
    """exp(-mean relative spread) of the long bones' lengths over the frames (F×20×3):
    1 for a rigid skeleton, lower when bones stretch from frame to frame."""
    x = np.asarray(joints, dtype=np.float64)
    if len(x) < 2:
        return 1.0
    lengths = np.linalg.norm(x[:, _LONG[:, 1]] - x[:, _LONG[:, 0]], axis=2)
    rel = lengths.std(axis=0) / np.maximum(lengths.mean(axis=0), 1e-9)
    return float(np.exp(-np.mean(rel)))


def poor_frames_warning(scores: list[float], names: list[str] | None = None) -> str | None:
    """One warning line for the frames scoring below POOR (None when there are none)."""
    bad = [i for i, s in enumerate(scores) if s < POOR]
    if not bad:
        return None
    unusable = [i for i in bad if scores[i] < UNUSABLE]
    label = (lambda i: names[i]) if names else str
    worst = sorted(bad, key=lambda i: scores[i])[:5]
    return (f"skeleton self-check: {len(bad)} of {len(scores)} frames poor (score < {POOR})"
            + (f", {len(unusable)} unusable (< {UNUSABLE}: no person-like shape, coded "
               "without skeletal deformation)" if unusable else "")
            + "; worst: " + ", ".join(f"{label(i)} {scores[i]:.2f}" for i in worst))

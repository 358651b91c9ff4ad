"""The 20-joint standard human model shared by every part of pccodec.

Joint order follows the STC paper's numbering (its equation 1 compares joints 2..5 with 6..9:
the two arms), shifted to 0-based. CShoulder is the root. Never reorder: skeleton files and
the bitstream's skeleton syntax index joints by these numbers.
"""
from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "CShoulder",                                      # 0  root (Torso)
    "LShoulder", "LElbow", "LWrist", "LHand",         # 1-4  LArm
    "RShoulder", "RElbow", "RWrist", "RHand",         # 5-8  RArm
    "Head",                                           # 9  Head
    "Spine", "Waist",                                 # 10-11 Torso
    "LHip", "LKnee", "LAnkle", "LFoot",               # 12-15 LLeg
    "RHip", "RKnee", "RAnkle", "RFoot",               # 16-19 RLeg
)
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}

PARENTS: tuple[int, ...] = (
    -1,
    0, 1, 2, 3,
    0, 5, 6, 7,
    0,
    0, 10,
    11, 12, 13, 14,
    11, 16, 17, 18,
)

COMPONENTS: dict[str, tuple[int, ...]] = {
    "Torso": (0, 10, 11),
    "Head": (9,),
    "LArm": (1, 2, 3, 4),
    "RArm": (5, 6, 7, 8),
    "LLeg": (12, 13, 14, 15),
    "RLeg": (16, 17, 18, 19),
}
COMPONENT_JOINT_COUNTS: dict[str, int] = {k: len(v) for k, v in COMPONENTS.items()}

# Left/right pairs, for mirror swaps in matching (arms, legs).
LEFT_RIGHT_PAIRS: tuple[tuple[int, int], ...] = ((1, 5), (2, 6), (3, 7), (4, 8),
                                                 (12, 16), (13, 17), (14, 18), (15, 19))

# STC intra-frame term: +1 pulls a joint toward its parent, -1 pushes the limb ends away.
LIMB_END_JOINTS: tuple[int, ...] = (3, 4, 7, 8, 14, 15, 18, 19)
BETA: tuple[int, ...] = tuple(0 if p < 0 else (-1 if j in LIMB_END_JOINTS else 1)
                              for j, p in enumerate(PARENTS))

# Bones: one per non-root joint, from PARENTS[j] to j. Bone index b names joint b's bone;
# bone 0 (the root) moves the torso as a whole.
NUM_BONES = NUM_JOINTS

# Every parent precedes its child, so joint order is already a topological order.
assert all(p < j for j, p in enumerate(PARENTS))


def parents_array() -> np.ndarray:
    """PARENTS as an int64 array."""
    return np.asarray(PARENTS, dtype=np.int64)


def bone_lengths(positions: np.ndarray) -> np.ndarray:
    """Lengths of the 19 parent→child bones of one skeleton (20×3) or many (F×20×3)."""
    pos = np.asarray(positions, dtype=np.float64)
    child = np.arange(1, NUM_JOINTS)
    par = parents_array()[1:]
    return np.linalg.norm(pos[..., child, :] - pos[..., par, :], axis=-1)

"""The predicted cloud of a frame: its reference frame (the GOP's key frame, or with
TOOL_PREVIOUS_REFERENCE a frame before it) deformed by the decoded bone transforms.

Decoder side (numpy + numba only). The skinning weights depend only on the reference, so a
decoder computes them once per reference with `reference_skin` and passes them to every
`predict_frame` from it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .skeleton_model import NUM_JOINTS
from .skinning_common import (SKIN_TOP_K, WEIGHT_ONE, check_joints, check_voxels, skin_voxels,
                              skinning_weights, transform_problem)
from .voxelise import voxelise


@dataclass(frozen=True)
class ReferenceSkin:
    """Per-reference skinning state: nearest bones and weights of each reference voxel."""

    bones: np.ndarray      # uint8 N×K
    weights: np.ndarray    # int32 N×K, rows sum to WEIGHT_ONE
    n_voxels: int


def reference_skin(ref_voxels: np.ndarray, ref_joints_q: np.ndarray, depth: int,
                   k: int = SKIN_TOP_K) -> ReferenceSkin:
    """Skinning weights of a decoded reference frame (once per reference)."""
    bones, weights = skinning_weights(ref_voxels, ref_joints_q, depth, k)
    return ReferenceSkin(bones, weights, int(bones.shape[0]))


def predict_frame(ref_voxels: np.ndarray, ref_colours: np.ndarray | None,
                  ref_joints_q: np.ndarray, transforms_q: np.ndarray | None, depth: int,
                  skin: ReferenceSkin | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The prediction of a frame from its reference frame.

    Returns unique voxels (int64 N'×3, Morton order) and their colours (uint8, or None without
    reference colours). `transforms_q=None` is `--motion none`: the reference as it is. Voxels
    that the deformation moves off the 2^depth grid are dropped; voxels that land on one cell
    merge.
    """
    vox = check_voxels(ref_voxels, depth)
    if ref_colours is not None:
        ref_colours = np.asarray(ref_colours)
        if ref_colours.shape != vox.shape or ref_colours.dtype != np.uint8:
            raise InputError("reference colours must be uint8 N×3 like the reference voxels")
    if transforms_q is None:
        return voxelise(vox, ref_colours, depth)
    joints = check_joints(ref_joints_q, depth)
    problem = transform_problem(transforms_q)
    if problem:
        raise InputError(problem)
    if skin is None:
        skin = reference_skin(vox, joints, depth)
    elif skin.n_voxels != vox.shape[0]:
        raise InputError(f"skinning weights are for {skin.n_voxels} voxels, "
                         f"the reference has {vox.shape[0]}")
    moved = skin_voxels(vox, skin.bones, skin.weights, transforms_q, joints)
    return voxelise(moved, ref_colours, depth)


def posed_joints(joints_q: np.ndarray, transforms_q: np.ndarray) -> np.ndarray:
    """The reference skeleton moved by the bone transforms: joint j rides on bone j alone
    (int64 20×3, may leave the grid). A predicted frame that carries no skeleton of its own
    shows this one (informative: nothing is predicted from it)."""
    bones = np.arange(NUM_JOINTS, dtype=np.uint8)[:, None]
    weights = np.full((NUM_JOINTS, 1), WEIGHT_ONE, dtype=np.int32)
    return skin_voxels(joints_q, bones, weights, transforms_q, joints_q)

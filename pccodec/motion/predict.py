"""The predicted cloud of a frame: the key frame deformed by the decoded bone transforms.

Decoder side (numpy + numba only). The skinning weights depend only on the key frame, so a
decoder computes them once per GOP with `key_frame_skin` and passes them to every
`predict_frame` of that GOP.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .skinning_common import (SKIN_TOP_K, check_joints, check_voxels, skin_voxels,
                              skinning_weights, transform_problem)
from .voxelise import voxelise


@dataclass(frozen=True)
class KeyFrameSkin:
    """Per-key-frame skinning state: nearest bones and weights of each key voxel."""

    bones: np.ndarray      # uint8 N×K
    weights: np.ndarray    # int32 N×K, rows sum to WEIGHT_ONE
    n_voxels: int


def key_frame_skin(key_voxels: np.ndarray, key_joints_q: np.ndarray, depth: int,
                   k: int = SKIN_TOP_K) -> KeyFrameSkin:
    """Skinning weights of a decoded key frame (once per GOP)."""
    bones, weights = skinning_weights(key_voxels, key_joints_q, depth, k)
    return KeyFrameSkin(bones, weights, int(bones.shape[0]))


def predict_frame(key_voxels: np.ndarray, key_colours: np.ndarray | None,
                  key_joints_q: np.ndarray, transforms_q: np.ndarray | None, depth: int,
                  skin: KeyFrameSkin | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The prediction of a frame from its key frame.

    Returns unique voxels (int64 N'×3, Morton order) and their colours (uint8, or None without
    key colours). `transforms_q=None` is `--motion none`: the key frame as it is. Voxels that
    the deformation moves off the 2^depth grid are dropped; voxels that land on one cell merge.
    """
    vox = check_voxels(key_voxels, depth)
    if key_colours is not None:
        key_colours = np.asarray(key_colours)
        if key_colours.shape != vox.shape or key_colours.dtype != np.uint8:
            raise InputError("key colours must be uint8 N×3 like the key voxels")
    if transforms_q is None:
        return voxelise(vox, key_colours, depth)
    joints = check_joints(key_joints_q, depth)
    problem = transform_problem(transforms_q)
    if problem:
        raise InputError(problem)
    if skin is None:
        skin = key_frame_skin(vox, joints, depth)
    elif skin.n_voxels != vox.shape[0]:
        raise InputError(f"skinning weights are for {skin.n_voxels} voxels, "
                         f"the key frame has {vox.shape[0]}")
    moved = skin_voxels(vox, skin.bones, skin.weights, transforms_q, joints)
    return voxelise(moved, key_colours, depth)

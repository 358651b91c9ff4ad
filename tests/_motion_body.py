"""A small synthetic body for the motion tests: the surface voxels of a union of capsules
around the bones of a 20-joint skeleton (y up, T-pose), regenerated for any pose."""
import numpy as np

from pccodec.motion import skinning_common as sc

UNITS_PER_METRE = 200.0
DEPTH = 9

# T-pose joints in metres, in skeleton_model order.
T_POSE_M = np.array([
    [0.00, 1.45, 0.0],
    [0.18, 1.43, 0.0], [0.45, 1.43, 0.0], [0.70, 1.43, 0.0], [0.80, 1.43, 0.0],
    [-0.18, 1.43, 0.0], [-0.45, 1.43, 0.0], [-0.70, 1.43, 0.0], [-0.80, 1.43, 0.0],
    [0.00, 1.70, 0.0],
    [0.00, 1.20, 0.0], [0.00, 1.00, 0.0],
    [0.10, 0.95, 0.0], [0.10, 0.52, 0.0], [0.10, 0.10, 0.0], [0.10, 0.03, 0.12],
    [-0.10, 0.95, 0.0], [-0.10, 0.52, 0.0], [-0.10, 0.10, 0.0], [-0.10, 0.03, 0.12],
])
# Capsule radius of bone j (segment PARENTS[j] -> j), metres; bone 0 has none.
RADII_M = np.array([0, .06, .045, .038, .035, .06, .045, .038, .035, .09, .14, .13,
                    .08, .075, .05, .04, .08, .075, .05, .04])
PARENTS = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 0, 10, 11, 12, 13, 14, 11, 16, 17, 18)


def t_pose_joints() -> np.ndarray:
    """T-pose joints in voxel units, centred on the 2^DEPTH grid."""
    j = T_POSE_M * UNITS_PER_METRE
    return j + np.array([256.0, 40.0, 256.0])


def body_voxels(joints: np.ndarray) -> np.ndarray:
    """Surface voxels (int64 N×3) of the union of the bone capsules around `joints`."""
    radii = RADII_M * UNITS_PER_METRE
    lo = np.floor(joints.min(axis=0) - radii.max() - 2).astype(int)
    hi = np.ceil(joints.max(axis=0) + radii.max() + 2).astype(int)
    inside = np.zeros(tuple(hi - lo + 1), dtype=bool)
    for b in range(1, 20):
        p, q, r = joints[PARENTS[b]], joints[b], radii[b]
        blo = np.floor(np.minimum(p, q) - r - 1).astype(int)
        bhi = np.ceil(np.maximum(p, q) + r + 1).astype(int)
        axes = [np.arange(blo[a], bhi[a] + 1) for a in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).astype(np.float64)
        e = q - p
        t = np.clip(((g - p) @ e) / max(e @ e, 1e-9), 0, 1)
        d = np.linalg.norm(g - (p + t[..., None] * e), axis=-1)
        sl = tuple(slice(blo[a] - lo[a], bhi[a] - lo[a] + 1) for a in range(3))
        inside[sl] |= d <= r
    core = inside.copy()
    for a in range(3):
        core[tuple(slice(1, None) if i == a else slice(None) for i in range(3))] &= \
            inside[tuple(slice(None, -1) if i == a else slice(None) for i in range(3))]
        core[tuple(slice(None, -1) if i == a else slice(None) for i in range(3))] &= \
            inside[tuple(slice(1, None) if i == a else slice(None) for i in range(3))]
    return np.argwhere(inside & ~core).astype(np.int64) + lo


def rotate_about(points: np.ndarray, pivot: np.ndarray, axis, degrees: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    a /= np.linalg.norm(a)
    th = np.radians(degrees)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    r = np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * (k @ k)
    return (points - pivot) @ r.T + pivot


def random_transforms(rng, spread: float, trans: int) -> np.ndarray:
    """Random quantised bone transforms: unit quaternions near identity, translations in
    [-trans, trans] (1/16 voxel)."""
    t = sc.identity_transforms()
    q = np.array([1.0, 0, 0, 0]) + spread * rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    t[:, :4] = np.round(q * sc.QUAT_ONE)
    t[:, 4:] = rng.integers(-trans, trans + 1, size=(20, 3))
    return t

"""Small synthetic coloured voxel clouds for the colour tests."""
import numpy as np


def shell_cloud(seed: int, n_target: int = 400, depth: int = 5, noise: float = 6.0):
    """Voxels near a sphere on a 2^depth grid (unique, random order) with smooth noisy colours."""
    rng = np.random.default_rng(seed)
    side = 1 << depth
    d = rng.normal(size=(n_target * 3, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = np.clip(np.rint(side / 2 + d * (side * 0.42)), 0, side - 1).astype(np.int64)
    vox = np.unique(pts, axis=0)[:n_target]
    vox = vox[rng.permutation(vox.shape[0])]
    base = np.stack([vox[:, 0] * 4 + 40, vox[:, 1] * 3 + 60, 200 - vox[:, 2] * 4], axis=1)
    col = np.clip(base + rng.normal(0, noise, size=base.shape), 0, 255).astype(np.uint8)
    return vox, col

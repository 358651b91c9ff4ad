"""Preview picture of a sequence: a few frames seen from the side, with the skeleton inside."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..motion.skeleton_model import PARENTS

_MAX_DRAWN = 60_000


def _view_axes(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal screen axis along the walk (or +z for walking in place) and depth axis."""
    travel = joints[-1].mean(axis=0) - joints[0].mean(axis=0)
    h = np.array([travel[0], 0.0, travel[2]])
    # Walking in place: look from the side, so the legs are seen swinging.
    if np.linalg.norm(h) < 0.1 * np.ptp(joints[..., 1]):
        h = np.array([0.0, 0.0, 1.0])
    h /= np.linalg.norm(h)
    depth = np.cross(h, [0.0, 1.0, 0.0])
    return h, depth


def render_preview(path: str | Path, clouds: list[tuple[np.ndarray, np.ndarray]],
                   joints: np.ndarray, frame_numbers: list[int], title: str = "") -> None:
    """Top row: the coloured points of each shown frame. Bottom row: the same frame with the
    points faded and the ground-truth skeleton drawn over them."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, depth = _view_axes(joints)
    n = len(clouds)
    half = 0.0
    for (pts, _), jt in zip(clouds, joints):
        u = pts @ h
        half = max(half, 0.55 * np.ptp(u), 0.55 * np.ptp(pts[:, 1]))
    fig, axes = plt.subplots(2, n, figsize=(3.2 * n, 7.2), squeeze=False)
    for k, ((pts, col), jt) in enumerate(zip(clouds, joints)):
        # A random subset: strided picks from the sorted voxels would draw bands.
        pick = np.random.default_rng(k).permutation(len(pts))[:_MAX_DRAWN]
        p, c = pts[pick].astype(np.float64), col[pick] / 255.0
        order = np.argsort(p @ depth, kind="stable")       # far points first
        u, v = p[order] @ h, p[order, 1]
        ju, jv = jt @ h, jt[:, 1]
        cu, cv = 0.5 * (u.min() + u.max()), 0.5 * (v.min() + v.max())
        for row in (0, 1):
            ax = axes[row, k]
            ax.set_facecolor("#3a3a3a")      # white texture areas must stay visible
            ax.scatter(u, v, c=c[order], s=1.0, marker=".", linewidths=0,
                       alpha=1.0 if row == 0 else 0.25)
            if row == 1:
                for j, par in enumerate(PARENTS):
                    if par >= 0:
                        ax.plot([ju[par], ju[j]], [jv[par], jv[j]], color="black", lw=3.0)
                        ax.plot([ju[par], ju[j]], [jv[par], jv[j]], color="lime", lw=1.6)
                ax.scatter(ju, jv, s=14, color="red", zorder=3, edgecolors="black",
                           linewidths=0.5)
            ax.set_xlim(cu - half, cu + half)
            ax.set_ylim(cv - half, cv + half)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
        axes[0, k].set_title(f"frame {frame_numbers[k]}", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)

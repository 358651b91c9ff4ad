"""PNG drawings of skeletons over their points (front and side views), for checking by eye."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..motion.skeleton_model import COMPONENTS, PARENTS

_COLOURS = {"Torso": "k", "Head": "k", "LArm": "tab:blue", "RArm": "tab:red",
            "LLeg": "tab:cyan", "RLeg": "tab:orange"}
_JOINT_COLOUR = {j: c for comp, c in _COLOURS.items() for j in COMPONENTS[comp]}


def _draw(ax, pts: np.ndarray, joints: np.ndarray, u: int, v: int) -> None:
    ax.scatter(pts[:, u], pts[:, v], s=0.2, c="0.75", linewidths=0)
    for j, p in enumerate(PARENTS):
        if p >= 0:
            ax.plot(joints[[p, j], u], joints[[p, j], v], "-", c=_JOINT_COLOUR[j], lw=1.5)
    ax.scatter(joints[:, u], joints[:, v], s=9, c=[_JOINT_COLOUR[j] for j in range(len(joints))],
               zorder=3)
    ax.set_aspect("equal")
    ax.axis("off")


def save_strip(path: str | Path, frames: list[np.ndarray], joints: np.ndarray,
               up: np.ndarray, labels: list[str] | None = None, max_points: int = 20000) -> None:
    """One PNG: per frame a front and a side view (left arm/leg blue/cyan, right red/orange)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    up = up / np.linalg.norm(up)
    ref = np.eye(3)[int(np.argmin(np.abs(up)))]
    ex = ref - up * (ref @ up)
    ex /= np.linalg.norm(ex)
    rot = np.stack([ex, up, np.cross(ex, up)])
    n = len(frames)
    fig, axes = plt.subplots(2, n, figsize=(1.6 * n, 6.4), squeeze=False)
    for i, pts in enumerate(frames):
        sub = pts[:: max(1, len(pts) // max_points)] @ rot.T
        jr = joints[i] @ rot.T
        _draw(axes[0, i], sub, jr, 0, 1)
        _draw(axes[1, i], sub, jr, 2, 1)
        axes[0, i].set_title(labels[i] if labels else str(i), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)

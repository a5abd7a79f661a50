"""Pictures of registration results (PNG, matplotlib without a display)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _axes_equal(ax, pts: np.ndarray) -> None:
    c = (pts.max(0) + pts.min(0)) / 2
    r = (pts.max(0) - pts.min(0)).max() / 2 or 1.0
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)


def plot_registration(
    source: np.ndarray,
    template: np.ndarray,
    T_template_source: np.ndarray,
    path: str | os.PathLike,
    title: str = "",
    max_points: int = 3000,
) -> Path:
    """Writes a two-panel PNG: the clouds before registration, and the source moved by
    ``T_template_source`` over the template. Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)

    def thin(p: np.ndarray) -> np.ndarray:
        return p if len(p) <= max_points else p[rng.choice(len(p), max_points, replace=False)]

    src, tmpl = thin(np.asarray(source)), thin(np.asarray(template))
    moved = src @ T_template_source[:3, :3].T + T_template_source[:3, 3]
    fig = plt.figure(figsize=(10, 4.8))
    for i, (pts, label) in enumerate([(src, "before"), (moved, "after")]):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        ax.scatter(*tmpl.T, s=1, c="tab:blue", label="template")
        ax.scatter(*pts.T, s=1, c="tab:red", label="source" if i == 0 else "source, registered")
        _axes_equal(ax, np.concatenate([tmpl, pts]))
        ax.set_title(label)
        ax.legend(loc="upper left", markerscale=6, fontsize=8)
        ax.view_init(elev=35, azim=-60)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""Contact sheets of prepared shapes, for a person to look at."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _draw(ax, P: np.ndarray, F: np.ndarray | None, color_axis: int = 1) -> None:
    """Front view (x right, y up) of one shape, triangles painter-sorted and shaded."""
    from matplotlib.collections import PolyCollection
    import matplotlib.pyplot as plt

    P = np.asarray(P, np.float64)
    if F is None or len(F) == 0:
        ax.scatter(P[:, 0], P[:, 1], s=0.5, c=P[:, 2], cmap="viridis")
    else:
        T = P[F]
        order = np.argsort(T[:, :, 2].mean(1))  # far (small z) first
        T = T[order]
        n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
        light = np.clip(n @ np.array([0.3, 0.4, 0.87]), 0, 1) * 0.75 + 0.25
        h = (T[:, :, color_axis].mean(1) - P[:, color_axis].min()) / (np.ptp(P[:, color_axis]) + 1e-12)
        rgb = plt.get_cmap("viridis")(h)[:, :3] * light[:, None]
        ax.add_collection(PolyCollection(T[:, :, :2], facecolors=rgb, edgecolors="none"))
    ax.set_xlim(P[:, 0].min() - 0.05, P[:, 0].max() + 0.05)
    ax.set_ylim(P[:, 1].min() - 0.05, P[:, 1].max() + 0.05)
    ax.set_aspect("equal")
    ax.axis("off")


def contact_sheet(shapes, path, title: str = "", columns: int = 8) -> Path:
    """Write a PNG grid of up to 16 shapes (front views); returns the path.

    shapes: objects with ``points`` (n, 3), ``faces`` (m, 3) or None, and ``name``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shapes = list(shapes)[:16]
    if not shapes:
        raise ValueError("contact_sheet: no shapes")
    rows = int(np.ceil(len(shapes) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(1.6 * columns, 3.0 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, s in zip(axes.ravel(), shapes):
        _draw(ax, s.points, s.faces)
        ax.set_title(s.name, fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
    return path

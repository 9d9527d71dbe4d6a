"""Contact sheets of meshes: a quick look at generated or prepared shapes (matplotlib only).

Each mesh is drawn as flat-shaded projected triangles (orthographic camera, back faces culled,
painter's algorithm), which is fast and looks like a render, unlike ``plot_trisurf``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["render_mesh", "contact_sheet"]

# (screen right, screen up, towards the viewer) in shape coordinates
FRONT_Y_UP = (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
"""canon's frame (FAUST's, and the anny source's): y up, facing +z."""
FRONT_Z_UP = (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0]))
"""anny's own frame: z up, facing -y."""


def _rotate_view(right, up, toward, yaw_deg):
    """Turn the camera about the ``up`` axis by ``yaw_deg`` degrees."""
    a = np.deg2rad(yaw_deg)
    r = np.cos(a) * right + np.sin(a) * toward
    t = -np.sin(a) * right + np.cos(a) * toward
    return r, up, t


def render_mesh(ax, V: np.ndarray, F: np.ndarray, view=FRONT_Y_UP, yaw: float = 20.0,
                color=(0.62, 0.72, 0.86), title: str | None = None) -> None:
    """Draw mesh (V (n, 3), F (m, 3)) into a matplotlib Axes, shaded by a headlight."""
    from matplotlib.collections import PolyCollection

    right, up, toward = _rotate_view(*[np.asarray(v, float) for v in view], yaw)
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    P = np.stack([V @ right, V @ up], 1)
    depth = V @ toward
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    facing = n @ toward
    keep = facing > 0
    light = np.array([0.35, 0.55, 0.75])
    light /= np.linalg.norm(light)
    ldir = light[0] * right + light[1] * up + light[2] * toward
    shade = 0.25 + 0.75 * np.clip(n[keep] @ ldir, 0, 1)
    spec = np.clip(n[keep] @ ldir, 0, 1) ** 24 * 0.25
    rgb = np.clip(np.asarray(color)[None, :] * shade[:, None] + spec[:, None], 0, 1)
    Fk = F[keep]
    order = np.argsort(depth[Fk].mean(1))  # far first
    polys = P[Fk[order]]
    pc = PolyCollection(polys, facecolors=rgb[order], edgecolors=rgb[order], linewidths=0.15,
                        antialiased=True)
    ax.add_collection(pc)
    lo, hi = P.min(0), P.max(0)
    c, h = (lo + hi) / 2, (hi - lo).max() / 2 * 1.05
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_aspect("equal")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=7, pad=2)


def contact_sheet(meshes, path, title: str | None = None, columns: int = 8,
                  panel: float = 1.5, dpi: int = 100, view=FRONT_Y_UP, yaw: float = 20.0,
                  limit: int = 16) -> Path:
    """Render a grid of up to ``limit`` meshes to a PNG; returns the path.

    meshes: :class:`~data_tools.shape.Shape` objects (``points``, ``faces``, ``name``) or
    tuples ``(V, F)`` / ``(V, F, label)``; a point cloud (no faces) is drawn as dots. path:
    the PNG (its folder is created; written atomically). view: (right, up, toward-viewer)
    axes, canon's y-up frame by default; yaw turns the camera about ``up`` (degrees).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .cache import atomic_write_bytes

    items = []
    for m in list(meshes)[:limit]:
        if hasattr(m, "points"):
            items.append((m.points, m.faces, getattr(m, "name", None)))
        else:
            items.append((m[0], m[1], m[2] if len(m) > 2 else None))
    if not items:
        raise ValueError("contact_sheet: no meshes to draw")
    ncols = min(columns, len(items))
    nrows = int(np.ceil(len(items) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(panel * ncols, panel * 1.6 * nrows),
                             squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, (V, F, label) in zip(axes.ravel(), items):
        if F is None or len(F) == 0:
            right, up, _ = _rotate_view(*[np.asarray(v, float) for v in view], yaw)
            P = np.asarray(V, np.float64)
            ax.scatter(P @ right, P @ up, s=0.3, c=P @ up, cmap="viridis")
            ax.set_aspect("equal")
            ax.set_axis_off()
            if label:
                ax.set_title(label, fontsize=7, pad=2)
        else:
            render_mesh(ax, V, F, view=view, yaw=yaw, title=label)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout(pad=0.3)
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white")
    plt.close(fig)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path

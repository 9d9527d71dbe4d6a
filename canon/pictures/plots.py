"""Figures: PCK curves, per-pair error matrices and colour transfer through maps
(evaluation), validation curves (training).

Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot state, no GUI
backend), so they can be drawn from worker processes and tests alike.
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Sequence

import numpy as np

from data_tools.cache import atomic_write_bytes

_AXES = {"x": 0, "y": 1, "z": 2}


def _save(fig, path) -> Path:
    """Write ``fig`` as a PNG to ``path`` atomically (an interrupted write leaves no half
    image behind); returns the path."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def _finish(fig, ax, path, title: str, legend: str | None) -> Path:
    """The line plots' common end: light grid, optional title and legend (at ``legend``,
    a matplotlib location), tight layout, atomic PNG write to ``path``."""
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    if legend:
        ax.legend(loc=legend, fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110)


def plot_pck(curves: dict, path, title: str = "", xlabel: str | None = None) -> Path:
    """Write a PCK plot to ``path`` (PNG).

    curves: ``{label: (thresholds (t,), fraction (t,))}``, drawn in order, the first one
    thicker (the overall curve). Thresholds are fractions of sqrt(target area).
    """
    fig = _figure(5.2, 4.0)
    ax = fig.add_subplot()
    for i, (label, (t, frac)) in enumerate(curves.items()):
        ax.plot(t, frac, lw=2.2 if i == 0 else 1.2, label=label,
                color="k" if i == 0 else None, zorder=3 if i == 0 else 2)
    ax.set_xlabel(xlabel or "geodesic error threshold (fraction of sqrt(area))")
    ax.set_ylabel("fraction of correspondences within threshold")
    lo, hi = (min(float(t[0]) for t, _ in curves.values()),
              max(float(t[-1]) for t, _ in curves.values())) if curves else (0.0, 0.25)
    ax.set_xlim(lo, hi)
    ax.set_ylim(0.0, 1.0)
    return _finish(fig, ax, path, title, legend="lower right" if curves else None)


def plot_curves(curves: dict, path, title: str = "", ylabel: str = "validation error") -> Path:
    """Write a PNG of training curves to ``path``, one line per run.

    curves: ``{label: (steps (t,), values (t,))}``, drawn in order; each line's lowest value
    is marked with a dot. y is the mean geodesic error the training loop logs.
    """
    fig = _figure(6.0, 4.0)
    ax = fig.add_subplot()
    for label, (steps, values) in curves.items():
        steps, values = np.asarray(steps), np.asarray(values, dtype=np.float64)
        (line,) = ax.plot(steps, values, lw=1.3, label=label)
        if len(values):
            i = int(np.argmin(values))
            ax.plot(steps[i], values[i], "o", ms=4, color=line.get_color())
    ax.set_xlabel("step")
    ax.set_ylabel(ylabel)
    return _finish(fig, ax, path, title, legend="upper right" if curves else None)


def plot_pair_matrix(names: Sequence[str], matrix: np.ndarray, path, title: str = "",
                     label: str = "mean geodesic error (x100)") -> Path:
    """Write a PNG heatmap of a per-pair quantity to ``path``.

    names: (n,) shape names; matrix: (n, n) float, ``matrix[i, j]`` the value of the pair
    names[i] -> names[j] (source row, target column), NaN where the pair was not evaluated
    (drawn blank). The colour scale runs from 0 to the 98th percentile, so one broken pair
    does not wash out the rest; cells above it take the top colour.
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    n = len(names)
    if matrix.shape != (n, n):
        raise ValueError(f"matrix must be ({n}, {n}) for {n} names, got {matrix.shape}")
    finite = matrix[np.isfinite(matrix)]
    top = float(np.percentile(finite, 98)) if finite.size else 1.0
    side = min(3.0 + 0.22 * n, 14.0)
    fig = _figure(side + 1.2, side)
    ax = fig.add_subplot()
    im = ax.imshow(np.ma.masked_invalid(matrix), cmap="viridis", vmin=0.0,
                   vmax=max(top, 1e-9), interpolation="nearest")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label=label)
    if n <= 60:
        ticks = np.arange(n)
        size = 7 if n <= 30 else 5
        ax.set_xticks(ticks, labels=list(names), rotation=90, fontsize=size)
        ax.set_yticks(ticks, labels=list(names), fontsize=size)
    ax.set_xlabel("target")
    ax.set_ylabel("source")
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def coordinate_colors(points: np.ndarray) -> np.ndarray:
    """A smooth colouring of a shape by its own coordinates.

    points: (n, 3). Returns (n, 3) float64 RGB in [0, 1]: each coordinate rescaled to its
    range, so nearby points get nearby colours and left/right, up/down, front/back differ.
    """
    p = np.asarray(points, dtype=np.float64)
    lo, hi = p.min(axis=0), p.max(axis=0)
    rgb = (p - lo) / np.where(hi > lo, hi - lo, 1.0)
    # Keep away from black and white so every part stays visible on a white page.
    return 0.1 + 0.8 * rgb


def transfer_colors(colors_y: np.ndarray, map_xy: np.ndarray) -> np.ndarray:
    """Pull colours on Y back to X through a map X -> Y.

    colors_y: (n_y, c); map_xy: (n_x,) int. Returns (n_x, c): ``colors_x = colors_y[map_xy]``.
    """
    return np.asarray(colors_y)[np.asarray(map_xy, dtype=np.int64)]


# Rotations (not permutations, which would mirror the picture) taking the world's up axis to
# the display's z; for y-up shapes the camera at display -y then looks at their +z side.
_TO_DISPLAY = {
    "z": np.eye(3),
    "y": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),
    "x": np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], float),
}


def _display(points, up: str) -> np.ndarray:
    q = np.asarray(points, dtype=np.float64) @ _TO_DISPLAY[up].T
    return q - (q.max(0) + q.min(0)) / 2


def _draw_shape(ax, q, faces, colors, azim: float) -> None:
    """One shape, already in display coordinates ``q`` (n, 3), on a 3D axis: shaded
    triangles when faces are given, else small dots."""
    if faces is not None and len(faces):
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        tri = q[faces]
        face_col = np.asarray(colors)[faces].mean(axis=1)
        # Lambert shading from a light near the camera, so the shape reads as 3D.
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
        a = np.deg2rad(azim + 25)
        light = np.array([np.cos(a), np.sin(a), 0.6])
        light /= np.linalg.norm(light)
        shade = 0.5 + 0.5 * np.abs(nrm @ light)
        coll = Poly3DCollection(tri, facecolors=np.clip(face_col * shade[:, None], 0, 1),
                                edgecolors="none", linewidths=0)
        ax.add_collection3d(coll)
    else:
        ax.scatter(q[:, 0], q[:, 1], q[:, 2], c=np.asarray(colors), s=1.5, linewidths=0,
                   depthshade=False)
    half = np.maximum(np.abs(q).max(axis=0), 1e-9)
    ax.set_xlim(-half[0], half[0])
    ax.set_ylim(-half[1], half[1])
    ax.set_zlim(-half[2], half[2])
    ax.set_box_aspect(tuple(half), zoom=1.0)
    ax.view_init(elev=8, azim=azim)
    ax.set_axis_off()


def render_pairs(items: Sequence[tuple], path, up: str = "y", title: str = "") -> Path:
    """Write a PNG of maps X -> Y shown as colour transfer, one pair per row.

    items: ``(shape_x, shape_y, map_xy, caption)`` with :class:`~data_tools.shape.Shape`
    objects and ``map_xy`` (n_x,) int. The target Y is coloured by :func:`coordinate_colors`
    and the source X by the colours pulled back through the map, source on the left. A good
    map gives the two shapes the same colours on corresponding parts. ``up``: the shapes'
    vertical axis (``"x"``, ``"y"`` or ``"z"``).
    """
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3d projection)

    if up not in _AXES:
        raise ValueError(f"up must be one of x, y, z, got {up!r}")
    n = max(len(items), 1)
    per_row = 1 if n == 1 else 2               # pairs per row, each pair two panels
    rows = -(-n // per_row)
    fig = _figure(4.2 * per_row, 3.6 * rows)
    for k, (x, y, map_xy, caption) in enumerate(items):
        colors_y = coordinate_colors(y.points)
        colors_x = transfer_colors(colors_y, map_xy)
        qx, qy = _display(x.points, up), _display(y.points, up)
        # Look across the thinner horizontal extent of the target, so its silhouette is
        # widest (a standing human from the front, a four-legged animal from the side).
        ext = qy.max(0) - qy.min(0)
        azim = -90.0 if ext[1] <= ext[0] else 0.0
        for c, (shape, q, colors, role) in enumerate(((x, qx, colors_x, "source"),
                                                      (y, qy, colors_y, "target"))):
            ax = fig.add_subplot(rows, 2 * per_row, 2 * k + c + 1, projection="3d")
            _draw_shape(ax, q, shape.faces, colors, azim)
            text = f"{role}: {shape.name}"
            if c == 0 and caption:
                text += f"\n{caption}"
            ax.set_title(text, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.92 if title else 0.97,
                        wspace=0.0, hspace=0.08)
    return _save(fig, path)

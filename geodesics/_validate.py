"""Input checks shared by every public entry of :mod:`geodesics`.

All checks raise ``ValueError`` naming the argument and the reason, and return arrays in the
package's dtype policy: ``V`` (n, 3) float64 C-contiguous, ``F`` (m, 3) int64 C-contiguous,
source indices (k,) int64.
"""

from __future__ import annotations

import numpy as np


def check_points(V, name: str = "V") -> np.ndarray:
    """(n, 3) array-like -> (n, 3) float64 C-contiguous; rejects empty, non-numeric, NaN/inf."""
    arr = np.asarray(V)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"empty mesh: {name} has no vertices")
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.floating)
                                 or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} must be a real-valued array, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise ValueError(f"{name} has non-finite coordinates (NaN or inf) at {bad.size} "
                         f"vertices, first at index {bad[0]}")
    return arr


def check_faces(F, n_vertices: int, name: str = "F") -> np.ndarray:
    """(m, 3) integer array-like -> (m, 3) int64 C-contiguous, every index in [0, n_vertices)."""
    arr = np.asarray(F)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (m, 3) (triangles), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"empty mesh: {name} has no faces")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer vertex indices, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    lo, hi = int(arr.min()), int(arr.max())
    if lo < 0 or hi >= n_vertices:
        bad = lo if lo < 0 else hi
        raise ValueError(f"{name} references vertex {bad}, outside [0, {n_vertices}) "
                         f"for a mesh with {n_vertices} vertices")
    degenerate = ((arr[:, 0] == arr[:, 1]) | (arr[:, 1] == arr[:, 2])
                  | (arr[:, 0] == arr[:, 2]))
    if degenerate.any():
        i = int(np.flatnonzero(degenerate)[0])
        raise ValueError(f"{name} has {int(degenerate.sum())} faces that repeat a vertex, "
                         f"first face {i}: {arr[i].tolist()}")
    return arr


def check_mesh(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Validate a triangle mesh; returns (V float64 (n, 3), F int64 (m, 3))."""
    V = check_points(V, "V")
    return V, check_faces(F, V.shape[0], "F")


def check_sources(sources, n: int, name: str = "sources") -> np.ndarray:
    """int or (k,) integer array-like -> (k,) int64, every index in [0, n); no negative wrap."""
    arr = np.asarray(sources)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be an int or a 1-D array of vertex indices, "
                         f"got shape {arr.shape}")
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.dtype == bool or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer vertex indices, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    lo, hi = int(arr.min()), int(arr.max())
    if lo < 0 or hi >= n:
        bad = lo if lo < 0 else hi
        raise ValueError(f"{name} index {bad} out of range [0, {n})")
    return arr

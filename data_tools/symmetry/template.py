"""Method 1, ``"template-reflection"``: the symmetry of a mirror-symmetric template (synthetic
humans) by reflecting it through its sagittal plane and matching vertices."""
from __future__ import annotations

import numpy as np


def template_reflection(points: np.ndarray, axis: int = 0, center: float | None = None,
                        tol: float | None = None) -> tuple[np.ndarray, float]:
    """Symmetry of a mirror-symmetric template by reflection and vertex matching.

    points: (n, 3) rest template; axis: the coordinate that the reflection negates (0 = x,
    anny's left-right axis); center: the plane's position on that axis (default: the mean of
    the coordinate's min and max). Returns ``(sym, mismatch)``: sym (n,) int64 with
    ``points[sym[v]]`` the vertex nearest to the mirror image of ``v``, and the largest distance
    between a mirrored vertex and its match. Raises ``ValueError`` when ``sym`` is not an
    involution or, with ``tol``, when the mismatch exceeds it (the template is not symmetric).
    """
    from scipy.spatial import cKDTree

    P = np.asarray(points, np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ValueError(f"points must be (n, 3), got {P.shape}")
    c = 0.5 * (P[:, axis].min() + P[:, axis].max()) if center is None else float(center)
    Q = P.copy()
    Q[:, axis] = 2 * c - Q[:, axis]
    dist, sym = cKDTree(P).query(Q)
    sym = sym.astype(np.int64)
    mismatch = float(dist.max())
    if not np.array_equal(sym[sym], np.arange(len(P))):
        bad = int((sym[sym] != np.arange(len(P))).sum())
        raise ValueError(f"reflection matching is not an involution ({bad} vertices): the "
                         f"template is not mirror-symmetric about axis {axis}")
    if tol is not None and mismatch > tol:
        raise ValueError(f"template is not mirror-symmetric: largest mismatch {mismatch:.3g} "
                         f"> tol {tol:.3g}")
    return sym, mismatch


# ----------------------------------------------------------------------------- 2. given

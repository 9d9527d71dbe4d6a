"""Ground-truth self-symmetry maps (left-right), as vertex involutions."""
from __future__ import annotations

import numpy as np


def symmetry_from_samples(n: int, corr: np.ndarray, sym_samples: np.ndarray,
                          ref_map: np.ndarray) -> np.ndarray:
    """Extend a symmetry given on reference samples to every vertex.

    n: number of vertices; corr: (s,) vertex of each sample; sym_samples: (s,) vertex that is
    the counterpart of sample i (FAUST_r ``*.sym.vts`` minus one); ref_map: (n,) sample of each
    vertex. Returns sym: (n,) int64, ``sym[v] = sym_samples[ref_map[v]]`` (the counterpart of
    the vertex's nearest sample).
    """
    sym = np.asarray(sym_samples, np.int64)[np.asarray(ref_map)]
    return sym.astype(np.int64)

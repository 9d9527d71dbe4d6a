"""Numba flags for every kernel in :mod:`canon._kernels`, kept in one place.

``CACHE`` writes compiled machine code next to the modules (``__pycache__``), so only the
first call in a fresh environment pays the compile (a few seconds per dtype); numba falls
back to a per-user cache directory when the package folder is read-only.

``FASTMATH`` lets LLVM reassociate sums and minima, which is what vectorises the row loops.
It also assumes no NaN or infinity: the public wrappers reject non-finite input, and the
float64 exactness checks in :mod:`canon._kernels.neighbors` are compiled without it.
"""
from __future__ import annotations

import numba

PARALLEL = True
FASTMATH = True
CACHE = True

#: Parallel kernel: ``prange`` loops are spread over numba's threads.
parallel_kernel = numba.njit(parallel=PARALLEL, fastmath=FASTMATH, cache=CACHE, nogil=True)
#: Serial helper called from the kernels above (same fast-math contract).
fast_helper = numba.njit(fastmath=FASTMATH, cache=CACHE, nogil=True)
#: Serial helper inlined into its caller at numba's level (so LLVM optimises them together).
fast_inline = numba.njit(fastmath=FASTMATH, cache=CACHE, nogil=True, inline="always")
#: Serial helper with IEEE semantics: sums in a fixed order, no reassociation.
strict_helper = numba.njit(fastmath=False, cache=CACHE, nogil=True)


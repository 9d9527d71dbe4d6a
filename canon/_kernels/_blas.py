"""Keep scipy's BLAS single-threaded while numba's threads call it.

The kernels call ``np.dot`` (which numba routes to the BLAS behind
``scipy.linalg.cython_blas``) from inside their parallel loops, one block of rows per
thread. A multi-threaded BLAS would then start its own threads under each of numba's, so
:func:`single_threaded_blas` sets the OpenBLAS shipped with scipy to one thread for the
duration of a call and restores it afterwards. Libraries it cannot find (another BLAS
vendor) are left alone: results are the same, only oversubscribed.
"""
from __future__ import annotations

import contextlib
import ctypes
import glob
import os
import threading

_PAIRS = (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
          ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
          ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
          ("openblas_get_num_threads", "openblas_set_num_threads"))
_lock = threading.Lock()
_state = {"controls": None, "depth": 0, "saved": []}


def _candidate_paths():
    import scipy
    import scipy.linalg.cython_blas  # noqa: F401  (loads the library numba will call)

    paths = set(glob.glob(os.path.join(os.path.dirname(os.path.dirname(scipy.__file__)),
                                       "scipy.libs", "*openblas*")))
    try:
        with open("/proc/self/maps") as f:
            paths.update(line.split()[-1] for line in f if "openblas" in line.lower()
                         and line.split()[-1].startswith("/"))
    except OSError:
        pass
    return sorted(paths)


def _controls():
    if _state["controls"] is None:
        found = []
        for path in _candidate_paths():
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for get_name, set_name in _PAIRS:
                if hasattr(lib, get_name) and hasattr(lib, set_name):
                    getter, setter = getattr(lib, get_name), getattr(lib, set_name)
                    getter.restype = ctypes.c_int
                    setter.argtypes = [ctypes.c_int]
                    found.append((getter, setter))
                    break
        _state["controls"] = found
    return _state["controls"]


@contextlib.contextmanager
def single_threaded_blas():
    """Context: scipy's OpenBLAS runs on the calling thread only (re-entrant)."""
    with _lock:
        if _state["depth"] == 0:
            _state["saved"] = []
            for getter, setter in _controls():
                _state["saved"].append((setter, getter()))
                setter(1)
        _state["depth"] += 1
    try:
        yield
    finally:
        with _lock:
            _state["depth"] -= 1
            if _state["depth"] == 0:
                for setter, n in _state["saved"]:
                    setter(n)

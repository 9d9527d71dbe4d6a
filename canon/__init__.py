"""canon: learned non-rigid shape matching by canonical embeddings (Sharma & Ovsjanikov).

Public API (imported lazily, so ``import canon`` is cheap)::

    model = canon.load_model("faust_r")                # a shipped model (canon.models), or a path
    phi_x = canon.embed(model, points_x)              # (n_x, k) float32
    phi_x, phi_y = canon.embed_pair(model, points_x, points_y)   # X matched to Y (partial X)
    map_xy = canon.match(points_x, points_y, model)   # (n_x,) int64: x_i -> y_{map_xy[i]}
    map_xy = canon.match(V_x, V_y, model, refine="zoomout", faces_x=F_x, faces_y=F_y)
    canon.softmap_apply(A, B, F)                      # S(A, B) @ F, never forming S
    canon.nearest_neighbors(A, B)                     # (n,) int64
    canon.match(points_x, points_y, model, search="csls")   # hubs penalised (canon.matching.neighbors)
    canon.csls_neighbors(A, B)                        # (n,) int64
    canon.models.names()                              # the shipped models (python -m canon models)

From the shell: ``python -m canon match A.off B.off --out DIR`` (docs/matching.md) and
``python -m canon models``.
"""
import os
from importlib import import_module

# OpenMP threads that spin while waiting starve the numba kernels and data work running beside
# torch on small CPUs (measured: a 64x64 matmul 2.4 ms spinning vs 0.016 ms passive under
# load). Must be set before torch loads OpenMP; a user's own setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"

_EXPORTS = {
    "load_model": "canon.matching.api",
    "embed": "canon.matching.api",
    "embed_pair": "canon.matching.api",
    "match": "canon.matching.api",
    "CheckpointError": "canon.checkpoint",
    "softmap_apply": "canon.losses.softmap",
    "nearest_neighbors": "canon.matching.neighbors",
    "csls_neighbors": "canon.matching.neighbors",
    "zoomout": "canon.matching.refine",
    "spectral_basis": "canon.matching.refine",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


#: modules reachable as attributes of ``canon``: the shipped models, and the old flat names of
#: the matching API and the match command
_SUBMODULES = {"models": "canon.models", "api": "canon.matching.api",
               "match_cli": "canon.cli.match"}


def __getattr__(name):
    if name in _SUBMODULES:
        value = import_module(_SUBMODULES[name])
        globals()[name] = value
        return value
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'canon' has no attribute {name!r}")

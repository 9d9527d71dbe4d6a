"""``python -m geodesics MESH --method exact|heat|graph --out D.npy [--jobs N]``.

Reads an OFF/PLY/OBJ/STL triangle mesh with libigl, writes its all-pairs (or ``--sources``)
geodesic distance matrix as a ``.npy`` (resumable: rerun the same command after an
interruption), and prints the mesh size, the matrix size and the wall time.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

import igl
import numpy as np

from .matrix import distance_matrix
from .solvers import SOLVERS, mesh_components


def _parse_sources(text: str, n: int) -> np.ndarray:
    """'0:100' (a range), '3,17,42' (a list) or a path to a .npy/.txt of indices."""
    if os.path.exists(text):
        arr = np.load(text) if text.endswith(".npy") else np.loadtxt(text, dtype=np.int64)
        return np.atleast_1d(np.asarray(arr, dtype=np.int64))
    if ":" in text:
        parts = [int(p) if p else None for p in text.split(":")]
        return np.arange(n, dtype=np.int64)[slice(*parts)]
    return np.array([int(p) for p in text.split(",") if p.strip()], dtype=np.int64)


def _raise_exit(signum, frame):
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m geodesics",
        description="Geodesic distance matrix of a triangle mesh, written to a resumable .npy.")
    p.add_argument("mesh", help="triangle mesh file (.off, .ply, .obj, .stl)")
    p.add_argument("--method", choices=sorted(SOLVERS), default="exact")
    p.add_argument("--out", default=None,
                   help="output .npy (default: <mesh name>_<method>.npy in the current folder)")
    p.add_argument("--jobs", type=int, default=None,
                   help="worker processes for exact (default: all available CPUs)")
    p.add_argument("--chunk-size", type=int, default=None, help="rows per resumable chunk")
    p.add_argument("--sources", default=None,
                   help="rows to compute: 'a:b', 'i,j,k' or a .npy/.txt of indices "
                        "(default: all vertices)")
    p.add_argument("--symmetrize", action="store_true",
                   help="store (D + D^T) / 2 (all pairs only)")
    p.add_argument("--float64", action="store_true", help="store float64 instead of float32")
    p.add_argument("--t-coef", type=float, default=None,
                   help="heat: diffusion time / mean edge length^2 (default 0.25 for the "
                        "extrapolated coarse level, 0.5 with --no-extrapolate)")
    p.add_argument("--refine", type=int, default=0,
                   help="heat: 1->4 subdivisions before solving (each ~4x slower; "
                        "1: ~0.6 %% instead of ~0.8 %% error on FAUST_r)")
    p.add_argument("--no-extrapolate", action="store_true",
                   help="heat: one level only (~1.7 %% error, ~5x faster) instead of the "
                        "two-level extrapolation (~0.8 %%)")
    p.add_argument("--backend", choices=["batched", "pp3d"], default=None,
                   help="heat: own batched solver on libigl operators (default) or "
                        "potpourri3d, one source at a time")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = p.parse_args(argv)

    if not os.path.isfile(args.mesh):
        p.error(f"{args.mesh}: no such file")
    try:
        V, F = igl.read_triangle_mesh(args.mesh)
    except Exception as exc:  # libigl raises assorted types on unreadable files
        p.error(f"{args.mesh}: cannot read mesh ({exc})")
    if V.size == 0 or F.size == 0:
        p.error(f"{args.mesh}: no vertices or no triangles read")
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    out = args.out or f"{os.path.splitext(os.path.basename(args.mesh))[0]}_{args.method}.npy"
    sources = None if args.sources is None else _parse_sources(args.sources, len(V))
    kwargs = {}
    if args.method == "heat":
        # only non-defaults, so the resume key matches a plain distance_matrix(...) call
        kwargs = {"t_coef": args.t_coef, "refine": args.refine or None,
                  "extrapolate": False if args.no_extrapolate else None,
                  "backend": None if args.backend == "batched" else args.backend}
        kwargs = {k: v for k, v in kwargs.items() if v is not None}
    elif (args.t_coef is not None or args.refine or args.no_extrapolate
          or args.backend is not None):
        p.error("--t-coef, --refine, --no-extrapolate and --backend apply to --method heat "
                "only")

    try:
        n_comp, _ = mesh_components(V, F)
    except ValueError as exc:
        p.error(f"{args.mesh}: {exc}")
    print(f"{args.mesh}: {len(V)} vertices, {len(F)} faces, {n_comp} component(s)")
    # SIGTERM (kill, batch schedulers) unwinds like Ctrl-C: workers are shut down and the
    # finished chunks stay recorded for the next run.
    in_main_thread = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, _raise_exit) if in_main_thread else None
    t0 = time.perf_counter()
    try:
        D = distance_matrix(V, F, method=args.method, sources=sources, out=out,
                            n_jobs=args.jobs, chunk_size=args.chunk_size,
                            progress=not args.no_progress,
                            dtype=np.float64 if args.float64 else np.float32,
                            symmetrize=args.symmetrize, solver_kwargs=kwargs)
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, old)
    dt = time.perf_counter() - t0
    print(f"{out}: {D.shape[0]} x {D.shape[1]} {D.dtype}, {D.nbytes / 2**20:.1f} MiB, "
          f"{args.method} in {dt:.2f} s ({1e3 * dt / max(1, D.shape[0]):.2f} ms per source, "
          f"including any resumed rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

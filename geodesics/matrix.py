"""Geodesic distance matrices: parallel, chunked, resumable.

:func:`distance_matrix` fills a (k, n) matrix row chunk by row chunk. With ``out`` a path the
matrix is a memory-mapped ``.npy`` and a sidecar ``<out>.progress.json`` records the finished
chunks and a content hash of the job (V, F, method, sources, dtype, chunk size, options), so
a rerun after an interruption resumes at the first unfinished chunk, and a rerun with
different input starts over instead of mixing rows. The sidecar is written before the matrix
file is created, replaced atomically (temporary file + ``os.replace``) only after a chunk's
rows are flushed, and removed when the matrix is complete: a ``.npy`` without a sidecar is a
finished matrix, whenever the process was killed.

Peak memory is the output matrix (none of it when ``out`` is a path) plus a few chunks.

An exact all-pairs matrix computes every pair once (:func:`once_targets`): source ``i``
yields ``d(i, j)`` for the ~n/2 vertices ``j`` that follow it cyclically, written to both
``D[i, j]`` and ``D[j, i]``. libigl's MMP spends ~3/4 of a full row tracing paths back from
the targets, so this costs ~0.63x the n full rows, and the result is exactly symmetric. A
chunk then writes rows *and* columns; a resumed run recomputes unfinished chunks, whose
writes are idempotent.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import os
import signal
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

import numpy as np
from tqdm.auto import tqdm

from ._validate import check_mesh, check_sources
from .solvers import SOLVERS

#: Bumped whenever the sidecar layout or the meaning of its hash changes.
FORMAT_VERSION = 1
_DEFAULT_CHUNK = {"exact": 8, "heat": 256, "graph": 256}


class _Interrupted(RuntimeError):
    """Raised by the ``_stop_after_chunks`` test hook to simulate a killed run."""


def sidecar_path(out) -> str:
    """Path of the progress file kept next to ``out`` while a matrix is incomplete."""
    return os.fspath(out) + ".progress.json"


def distance_matrix(V, F, method: str = "exact", sources=None, out=None, *,
                    n_jobs: int | None = None, chunk_size: int | None = None,
                    progress: bool = True, dtype=np.float32, symmetrize: bool = False,
                    solver_kwargs: dict | None = None, _stop_after_chunks: int | None = None):
    """Geodesic distances from ``sources`` to every vertex, as a (k, n) matrix.

    V: (n, 3) float64 vertex positions. F: (m, 3) int64 triangles.
    method: ``"exact"`` (MMP, parallel over processes), ``"heat"`` or ``"graph"`` (both run
        serially in-process: a row costs about a millisecond, less than shipping it between
        processes).
    sources: (k,) int vertex indices, or None for all pairs (k = n, row i = vertex i).
    out: None to return an in-memory array, or a path: the matrix is written into a
        memory-mapped ``.npy`` there (``np.lib.format.open_memmap``) and returned as that
        memmap; an interrupted run with the same input resumes (see the module docstring).
        An existing file without a matching sidecar is overwritten.
    n_jobs: worker processes for ``"exact"``; None uses every CPU this process may run on.
    chunk_size: rows per chunk, the unit of parallel work and of resumption (default 8 for
        exact, 256 for heat and graph).
    progress: show a tqdm progress bar (rows done / k).
    dtype: floating dtype of the result, float32 by default.
    symmetrize: replace an all-pairs matrix by (D + D^T) / 2, in place, blockwise. Off by
        default: exact MMP is symmetric only to ~1e-6 relative, and the heat method's own
        asymmetry (mean |d_ij - d_ji| / d ~0.36 % on FAUST_r) is part of its error;
        averaging removes it and slightly lowers the heat error (0.77 % -> 0.73 % on
        tr_reg_080). Requires ``sources=None``.
    solver_kwargs: extra keyword arguments for the solver class (e.g. ``{"t_coef": 0.5}``
        for heat); they are part of the resume hash.

    Distances between different connected components are np.inf for every method (see
    :func:`geodesics.finite_fill` for how evaluation replaces them). An exact all-pairs
    matrix (``sources=None``) is exactly symmetric: each pair is computed once (module
    docstring).

    Returns (k, n) ``dtype`` ndarray, or np.memmap when ``out`` is given.
    """
    V, F, src, dtype, chunk_size, n_jobs = _checked_job(V, F, method, sources, symmetrize,
                                                         dtype, chunk_size, n_jobs)
    n = V.shape[0]
    kwargs = dict(solver_kwargs or {})
    k = len(src)
    n_chunks = math.ceil(k / chunk_size)
    once = method == "exact" and sources is None

    key = _job_key(V, F, method, src, dtype, chunk_size, symmetrize, kwargs, once=once)
    D, state = _open_output(out, (k, n), dtype, key)
    side = None if out is None else sidecar_path(out)
    done = set(state["done"])
    pending = [c for c in range(n_chunks) if c not in done]

    bar = tqdm(total=k, initial=sum(_rows(c, chunk_size, k) for c in done), unit="row",
               desc=f"geodesics {method}", disable=not progress, leave=False)
    commit = _Commit(D, state, side, bar, chunk_size, once, _stop_after_chunks)
    try:
        if state["phase"] == "rows" and pending:
            _compute_chunks(V, F, method, kwargs, src, dtype, chunk_size, pending, n_jobs,
                            commit, once)
    finally:
        bar.close()
    _finish(D, state, side, symmetrize)
    return D


def _compute_chunks(V, F, method, kwargs, src, dtype, chunk_size, pending, n_jobs, commit,
                    once):
    """Computes the chunks ``pending`` (rows src[c * chunk_size:(c + 1) * chunk_size] of
    chunk c) and hands each to ``commit(c, rows)``: in this process for heat and graph (or a
    single worker), else in a pool of up to n_jobs processes."""
    workers = min(n_jobs, len(pending)) if method == "exact" else 1
    if workers == 1:
        solver = SOLVERS[method](V, F, **kwargs)
        for c in pending:
            a = c * chunk_size
            commit(c, _chunk(solver, src[a:a + chunk_size], dtype, once))
    else:
        _run_pool(V, F, method, kwargs, src, dtype, chunk_size, pending, workers,
                  commit, once)


def _finish(D, state, side, symmetrize):
    """After every row: D (n, n) made symmetric in place when asked (the sidecar, if any,
    records that phase first, so that a resumed run does it again), then the sidecar removed."""
    if symmetrize:
        if side is not None and state["phase"] != "symmetrize":
            state["phase"] = "symmetrize"
            _write_json(side, state)
        symmetrize_inplace(D)
    if side is not None:
        D.flush()
        os.remove(side)


def _checked_job(V, F, method, sources, symmetrize, dtype, chunk_size, n_jobs):
    """:func:`distance_matrix`'s arguments checked (ValueError naming the first bad one) and
    resolved: (V (n, 3) float64, F (m, 3) int64, src (k,) int64 the sources, dtype, chunk_size
    and n_jobs as positive ints, their defaults filled in)."""
    if method not in SOLVERS:
        raise ValueError(f"method must be one of {sorted(SOLVERS)}, got {method!r}")
    V, F = check_mesh(V, F)
    n = V.shape[0]
    src = np.arange(n, dtype=np.int64) if sources is None else check_sources(sources, n)
    if symmetrize and sources is not None:
        raise ValueError("symmetrize needs the all-pairs matrix (sources=None)")
    dtype = np.dtype(dtype)
    if not np.issubdtype(dtype, np.floating):
        raise ValueError(f"dtype must be a floating type, got {dtype}")
    if chunk_size is None:
        chunk_size = _DEFAULT_CHUNK[method]
    if int(chunk_size) != chunk_size or chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    chunk_size = int(chunk_size)
    if n_jobs is None:
        n_jobs = _available_cpus()
    if int(n_jobs) != n_jobs or n_jobs < 1:
        raise ValueError(f"n_jobs must be a positive integer, got {n_jobs!r}")
    return V, F, src, dtype, chunk_size, n_jobs


class _Commit:
    """Stores a finished chunk c into D (k, n): its rows (r, n), or, when ``once``, one
    (targets, distances) pair per source written both ways (D[i, t] and D[t, i]); with a
    sidecar, the rows are flushed before the sidecar records the chunk done. The
    ``_stop_after_chunks`` test hook raises :class:`_Interrupted` after that many chunks."""

    def __init__(self, D, state, side, bar, chunk_size, once, stop_after):
        self.D, self.state, self.side, self.bar = D, state, side, bar
        self.chunk_size, self.once, self.stop_after = chunk_size, once, stop_after
        self.finished_here = 0

    def __call__(self, c, rows):
        D = self.D
        a = c * self.chunk_size
        if self.once:  # rows: one (targets, distances) pair per source
            for i, (t, d) in enumerate(rows, start=a):
                D[i, t] = d
                D[t, i] = d
                D[i, i] = 0.0
        else:
            D[a:a + len(rows)] = rows
        if self.side is not None:
            D.flush()  # rows reach the file before the sidecar says they are there
            self.state["done"].append(c)
            _write_json(self.side, self.state)
        self.bar.update(len(rows))
        self.finished_here += 1
        if self.stop_after is not None and self.finished_here >= self.stop_after:
            raise _Interrupted(f"stopped after {self.finished_here} chunks (test hook)")


def once_targets(i: int, n: int) -> np.ndarray:
    """The vertices j whose pair {i, j} source ``i`` computes when every pair of an n-vertex
    all-pairs matrix is computed once -> (~n/2,) int64.

    j = i+1, ..., i+(n-1)//2 (mod n), and for even n also i + n/2 when i < n/2: every
    unordered pair {i, j}, i != j, belongs to exactly one of its two vertices, and every
    source gets the same number of targets (within one), so chunks cost alike.
    """
    m = (n - 1) // 2 + (1 if n % 2 == 0 and i < n // 2 else 0)
    return (i + 1 + np.arange(m, dtype=np.int64)) % n


def symmetrize_inplace(D, block: int = 1024):
    """D: (n, n) float array (ndarray or memmap), replaced in place by (D + D^T) / 2.

    Works on ``block`` x ``block`` tiles (each pair of tiles read before either is written),
    so extra memory is a few tiles; rerunning on a symmetric matrix leaves it unchanged.
    Returns D.
    """
    n = D.shape[0]
    if D.ndim != 2 or D.shape[1] != n:
        raise ValueError(f"symmetrize needs a square matrix, got shape {D.shape}")
    for a in range(0, n, block):
        for c in range(a, n, block):
            X = np.asarray(D[a:a + block, c:c + block], dtype=np.float64)
            Y = np.asarray(D[c:c + block, a:a + block], dtype=np.float64)
            avg = (X + Y.T) / 2
            D[a:a + block, c:c + block] = avg
            D[c:c + block, a:a + block] = avg.T
    return D


def finite_fill(D, per: str = "shape", inplace: bool = False):
    """D: (k, n) float array -> (k, n) same dtype, every np.inf replaced by a finite distance.

    Evaluation treats an unreachable pair (target in another connected component) as the
    shape's largest finite geodesic distance: ``per="shape"`` (default) uses the largest
    finite entry of the whole matrix, ``per="row"`` the largest finite entry of the same row
    (falling back to the shape's when a row has none). NaN entries are left as they are.
    Works in row blocks, so a memmap can be filled with ``inplace=True`` in bounded memory.
    """
    if per not in ("shape", "row"):
        raise ValueError(f"per must be 'shape' or 'row', got {per!r}")
    if D.ndim != 2:
        raise ValueError(f"D must be a 2-D matrix, got shape {D.shape}")
    if not np.issubdtype(D.dtype, np.floating):
        raise ValueError(f"D must be a floating array, got dtype {D.dtype}")
    out = D if inplace else np.array(D, copy=True)
    step = max(1, (1 << 22) // max(1, D.shape[1]))
    shape_max = -np.inf
    for a in range(0, D.shape[0], step):
        blk = np.asarray(out[a:a + step])
        fin = np.isfinite(blk)
        if fin.any():
            shape_max = max(shape_max, float(blk[fin].max()))
    if shape_max == -np.inf:
        if D.size and np.isinf(np.asarray(D)).any():
            raise ValueError("D has no finite entry to fill unreachable pairs with")
        return out
    for a in range(0, D.shape[0], step):
        blk = np.asarray(out[a:a + step])
        inf = np.isposinf(blk)
        if not inf.any():
            continue
        if per == "shape":
            fill = np.full((blk.shape[0], 1), shape_max)
        else:
            fill = np.where(np.isfinite(blk), blk, -np.inf).max(axis=1, keepdims=True)
            fill[~np.isfinite(fill)] = shape_max
        out[a:a + step] = np.where(inf, fill.astype(blk.dtype), blk)
    return out


# --------------------------------------------------------------------------- internals


def _rows(c: int, chunk_size: int, k: int) -> int:
    return min(chunk_size, k - c * chunk_size)


def _available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _job_key(V, F, method, src, dtype, chunk_size, symmetrize, kwargs, once=False) -> str:
    h = hashlib.sha256()
    h.update(f"geodesics.distance_matrix v{FORMAT_VERSION}\0".encode())
    for arr in (V, F, src):
        h.update(str(arr.shape).encode())
        h.update(np.ascontiguousarray(arr).tobytes())
    meta = {"method": method, "dtype": dtype.str, "chunk_size": chunk_size,
            "symmetrize": bool(symmetrize), "kwargs": {k: repr(v) for k, v in kwargs.items()}}
    if once:  # chunks of the pairs-once scheme write columns too: never mix with full rows
        meta["pairs"] = "once"
    # A solver whose rows changed without a change of its arguments carries a VERSION, so a
    # run of the old code is not resumed with the new one (absent: key as before).
    version = getattr(SOLVERS[method], "VERSION", None)
    if version is not None:
        meta["solver_version"] = version
    h.update(json.dumps(meta, sort_keys=True).encode())
    return h.hexdigest()


def _write_json(path: str, obj) -> None:
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as fh:
        json.dump(obj, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _read_json(path: str):
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def _open_output(out, shape, dtype, key):
    """Returns (matrix, state); state = {"key", "done": [chunk ids], "phase"}."""
    fresh = {"version": FORMAT_VERSION, "key": key, "done": [], "phase": "rows"}
    if out is None:
        return np.empty(shape, dtype=dtype), fresh
    path, side = os.fspath(out), sidecar_path(out)
    state = _read_json(side) if os.path.exists(side) else None
    if state is not None and state.get("key") == key and os.path.exists(path):
        try:
            D = np.lib.format.open_memmap(path, mode="r+")
        except (OSError, ValueError):
            D = None
        if D is not None and D.shape == tuple(shape) and D.dtype == dtype:
            state.setdefault("phase", "rows")
            return D, state
        del D
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    # the sidecar first: a matrix without one is finished, so none may exist unfinished
    # without it, even for an instant (a sidecar without its matrix starts over)
    _write_json(side, fresh)
    D = np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=tuple(shape))
    return D, fresh


# Worker processes hold one solver each, built once by the initializer.
_WORKER = {}


def _init_worker(V, F, method, kwargs, parent_pid):
    _die_with_parent(parent_pid)
    _WORKER["solver"] = SOLVERS[method](V, F, **kwargs)


def _die_with_parent(parent_pid):
    """Linux: have the kernel SIGTERM this worker when the parent dies (e.g. kill -9), so
    an interrupted run leaves no orphans computing rows nobody will read."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent_pid:  # parent died before prctl took effect
        os._exit(1)


def _chunk(solver, rows_src, dtype, once: bool):
    """One chunk's result: a (r, n) ``dtype`` block of rows, or, when ``once``, one
    (targets (t,) int64, distances (t,) ``dtype``) pair per source (:func:`once_targets`)."""
    if not once:
        rows = solver.distances(rows_src)
        bad = np.flatnonzero(np.isnan(rows).any(axis=1))
        if bad.size:
            raise FloatingPointError(
                f"{type(solver).__name__}: NaN distances in {bad.size} of {len(rows)} rows "
                f"(first from source {int(rows_src[bad[0]])}); nothing of this chunk is stored")
        return rows.astype(dtype, copy=False)
    out = []
    for i in rows_src:
        t = once_targets(int(i), solver.n)
        out.append((t, solver.distances_to(int(i), t).astype(dtype, copy=False)))
    return out


def _work(c, rows_src, dtype, once):
    return c, _chunk(_WORKER["solver"], rows_src, dtype, once)


def _run_pool(V, F, method, kwargs, src, dtype, chunk_size, pending, workers, commit,
              once=False):
    # spawn, not fork: the parent may hold threads (tqdm, BLAS, a training job's torch).
    ctx = multiprocessing.get_context("spawn")
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(V, F, method, kwargs, os.getpid()))
    todo = iter(pending)
    in_flight = set()
    try:
        # At most 2 chunks per worker in flight: results wait for the parent, not pile up.
        for c in todo:
            in_flight.add(ex.submit(_work, c, src[c * chunk_size:(c + 1) * chunk_size], dtype,
                                    once))
            if len(in_flight) >= 2 * workers:
                break
        while in_flight:
            finished, in_flight = wait(in_flight, return_when=FIRST_COMPLETED)
            for fut in finished:
                c, rows = fut.result()
                commit(c, rows)
                nxt = next(todo, None)
                if nxt is not None:
                    in_flight.add(ex.submit(_work, nxt, src[nxt * chunk_size:
                                                            (nxt + 1) * chunk_size], dtype,
                                            once))
    finally:
        ex.shutdown(wait=True, cancel_futures=True)

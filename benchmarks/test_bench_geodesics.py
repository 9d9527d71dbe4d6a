"""Geodesic solvers side by side: time per source and mean relative error against exact.

    PYTHONPATH=. pytest benchmarks/test_bench_geodesics.py --benchmark-group-by=group \
        --benchmark-columns=min,mean,rounds

Cases: a generated bumpy grid (always runs) and FAUST_r ``tr_reg_080`` (5000 vertices; skipped
when FAUST_r is absent: ``conftest.require_dataset``). Each record's
``extra_info`` holds ``per_source_s``, ``mean_rel_err`` (mean of |d - d_exact| / d_exact over
all pairs with d_exact > 0, the source's own zero excluded) and ``speedup_vs_exact`` (exact's
seconds per source, timed in the same run, over the method's); a table of the three is
printed at the end of the module. Batched methods (the heat solvers) are timed on a batch of
``GEODESICS_BENCH_BATCH`` sources, the all-pairs setting ``distance_matrix`` runs them in;
exact and graph on the reference sources. ``test_exact_pairs_once`` times, on the same
sources, a full exact row against the ~n/2 targets each source computes when an all-pairs
matrix computes every pair once (``geodesics.matrix.once_targets``), and reports the ratio.
``test_exact_all_pairs_2procs`` extrapolates the exact all-pairs wall time (pairs once, as
``distance_matrix`` runs it) on 2 processes from two partial runs (the slope between them
removes the pool start-up). Light by default; heavier via the environment:

    GEODESICS_BENCH_SOURCES  reference sources per mesh (default 6)
    GEODESICS_BENCH_BATCH    sources per timed heat batch (default 64; the reference sources
                             are its first rows)
    GEODESICS_BENCH_EXACT    path of an exact (n, n) matrix of the FAUST mesh (e.g. from
                             ``python -m geodesics ... --method exact``): the error is then
                             taken over the whole heat batch, not only the reference rows
    GEODESICS_BENCH_PAR      sources in the larger 2-process exact run (default 32)
    GEODESICS_BENCH_FULL=1   also time heat all-pairs on FAUST_r into a memmap
"""

import os
import time
import tracemalloc

import igl
import numpy as np
import pytest

import geodesics as g
from geodesics.matrix import _run_pool, once_targets

N_SRC = int(os.environ.get("GEODESICS_BENCH_SOURCES", "6"))
N_BATCH = int(os.environ.get("GEODESICS_BENCH_BATCH", "64"))
EXACT_NPY = os.environ.get("GEODESICS_BENCH_EXACT", "")
N_PAR = int(os.environ.get("GEODESICS_BENCH_PAR", "32"))
FULL = os.environ.get("GEODESICS_BENCH_FULL", "") not in ("", "0")
FAUST_MESH = ("FAUST_r", "off", "tr_reg_080.off")      # found by conftest.require_dataset

_CACHE = {}


def _mesh(name):
    if name == "grid":
        V2, F = igl.triangulated_grid(40, 40)
        z = 0.2 * np.sin(3 * V2[:, 0]) * np.cos(2 * V2[:, 1])
        return np.c_[V2, z], F.astype(np.int64)
    from conftest import require_dataset

    V, F = igl.read_triangle_mesh(str(require_dataset(FAUST_MESH[0]).joinpath(*FAUST_MESH[1:])))
    return np.ascontiguousarray(V, np.float64), np.ascontiguousarray(F, np.int64)


def _reference(name):
    """(V, F, sources, exact rows, exact seconds per source), computed once per mesh."""
    if name not in _CACHE:
        V, F = _mesh(name)
        src = np.random.default_rng(0).choice(len(V), N_SRC, replace=False)
        t0 = time.perf_counter()
        E = g.exact_geodesic(V, F, src)
        _CACHE[name] = (V, F, src, E, (time.perf_counter() - t0) / N_SRC)
    return _CACHE[name]


def _rel_err(D, E):
    m = E > 0
    return float(np.mean(np.abs(D - E)[m] / E[m]))


MESHES = ["grid", "faust"]
METHODS = {
    "exact": dict(cls=g.ExactSolver, kw={}),
    # default: two-level (mesh + 1->4 subdivision) Richardson-extrapolated, batched
    "heat": dict(cls=g.HeatSolver, kw={}, batched=True),
    "heat_refine1": dict(cls=g.HeatSolver, kw={"refine": 1}, batched=True),
    "heat_single": dict(cls=g.HeatSolver, kw={"extrapolate": False}, batched=True),
    "heat_single_refine1": dict(cls=g.HeatSolver, kw={"extrapolate": False, "refine": 1},
                                batched=True),
    # the previous default: potpourri3d, one source at a time
    "heat_pp3d": dict(cls=g.HeatSolver, kw={"extrapolate": False, "backend": "pp3d"},
                      batched=True),
    "graph": dict(cls=g.GraphSolver, kw={}),
}
_SUMMARY = {}


def _batch(name, V, src):
    """(sources, exact rows or None for rows beyond the reference ones) of a heat batch."""
    n = len(V)
    rest = np.setdiff1d(np.arange(n), src)
    extra = np.random.default_rng(1).choice(rest, max(0, min(N_BATCH, n) - len(src)),
                                            replace=False)
    batch = np.r_[src, extra].astype(np.int64)
    E_all = None
    if name == "faust" and EXACT_NPY and os.path.exists(EXACT_NPY):
        M = np.load(EXACT_NPY, mmap_mode="r")
        if M.shape == (n, n):
            E_all = np.asarray(M[batch], dtype=np.float64)
    return batch, E_all


@pytest.fixture(scope="module", autouse=True)
def _summary_table(request):
    yield
    if not _SUMMARY:
        return
    lines = ["", "geodesics: per source, speed-up over exact (same run), mean relative error",
             f"{'mesh':8} {'method':22} {'ms/source':>10} {'x exact':>9} {'mean rel err':>13}"
             f" {'err rows':>9}"]
    for (mesh, method), r in sorted(_SUMMARY.items()):
        lines.append(f"{mesh:8} {method:22} {1e3 * r['per_source_s']:10.3f} "
                     f"{r['speedup_vs_exact']:9.1f} {100 * r['mean_rel_err']:12.3f}% "
                     f"{r['err_rows']:9d}")
    capman = request.config.pluginmanager.getplugin("capturemanager")
    tr = request.config.pluginmanager.getplugin("terminalreporter")
    with capman.global_and_fixture_disabled():  # print past pytest's output capture
        for line in lines:
            (tr.write_line if tr is not None else print)(line)


@pytest.mark.parametrize("method", list(METHODS))
@pytest.mark.parametrize("mesh", MESHES)
def test_per_source(benchmark, mesh, method):
    V, F, src, E, exact_s = _reference(mesh)
    spec = METHODS[method]
    batch, E_all = _batch(mesh, V, src) if spec.get("batched") else (src, None)
    benchmark.group = f"geodesics, {mesh} ({len(V)} vertices)"
    t0 = time.perf_counter()
    solver = spec["cls"](V, F, **spec["kw"])
    precompute = time.perf_counter() - t0
    if method == "exact":
        D = benchmark.pedantic(solver.distances, args=(batch,), rounds=1, iterations=1)
    else:
        solver.distances(batch[:2])  # compile / warm up
        D = benchmark(solver.distances, batch)
    per_source = benchmark.stats.stats.min / len(batch)
    if E_all is not None:
        err, rows = _rel_err(D, E_all), len(batch)
    else:
        err, rows = _rel_err(D[:len(src)], E), len(src)
    info = dict(n_vertices=len(V), n_sources=len(batch), precompute_s=precompute,
                per_source_s=per_source, mean_rel_err=err, err_rows=rows,
                speedup_vs_exact=exact_s / per_source, exact_per_source_s=exact_s)
    benchmark.extra_info.update(info, **{k: repr(v) for k, v in spec["kw"].items()})
    _SUMMARY[(mesh, method)] = info


@pytest.mark.parametrize("mesh", MESHES)
def test_exact_pairs_once(benchmark, mesh):
    """Exact, per source: the ~n/2 targets of the pairs-once scheme against a full row."""
    V, F, src, E, exact_s = _reference(mesh)
    solver = g.ExactSolver(V, F)
    n = len(V)
    benchmark.group = f"geodesics, {mesh} ({n} vertices)"

    def half_rows():
        return [solver.distances_to(int(i), once_targets(int(i), n)) for i in src]

    rows = benchmark.pedantic(half_rows, rounds=1, iterations=1)
    for r, i in enumerate(src):  # the same numbers as the full rows
        np.testing.assert_allclose(rows[r], E[r, once_targets(int(i), n)], rtol=1e-12)
    per_source = benchmark.stats.stats.min / len(src)
    benchmark.extra_info.update(n_vertices=n, n_sources=len(src), per_source_s=per_source,
                                full_row_per_source_s=exact_s,
                                speedup_vs_full_rows=exact_s / per_source)


def test_exact_all_pairs_2procs(benchmark):
    """Extrapolated exact all-pairs wall time with n_jobs=2 on FAUST_r (target <= 600 s),
    pairs once as :func:`geodesics.distance_matrix` computes an all-pairs matrix."""
    V, F = _mesh("faust")
    n, small = len(V), max(2, N_PAR // 4)
    benchmark.group = "exact all pairs, 2 processes, FAUST_r"

    def run(k):  # the first k sources, 2 per chunk, through distance_matrix's worker pool
        t0 = time.perf_counter()
        _run_pool(V, F, "exact", {}, np.arange(n), np.float32, 2, list(range(k // 2)), 2,
                  lambda c, rows: None, once=True)
        return time.perf_counter() - t0

    t_small = run(small)
    t_big = benchmark.pedantic(run, args=(N_PAR,), rounds=1, iterations=1)
    slope = (t_big - t_small) / (N_PAR - small)  # steady-state seconds per source, 2 procs
    benchmark.extra_info.update(
        n_vertices=n, sources_measured=[small, N_PAR], wall_s=[t_small, t_big],
        per_source_2procs_s=slope, startup_s=t_small - small * slope,
        extrapolated_all_pairs_s=t_small + slope * (n - small),
        loadavg_1min=os.getloadavg()[0])


@pytest.mark.parametrize("mesh", ["grid"] + (["faust"] if FULL else []))
def test_heat_all_pairs_memmap(benchmark, mesh, tmp_path):
    """Heat all-pairs into a memmap; records Python-heap peak against the output size."""
    V, F = _mesh(mesh)
    out = tmp_path / "D.npy"
    benchmark.group = "heat all pairs into a memmap"

    def run():
        tracemalloc.start()
        g.distance_matrix(V, F, "heat", out=out, progress=False)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return peak

    peak = benchmark.pedantic(run, rounds=1, iterations=1)
    benchmark.extra_info.update(n_vertices=len(V), output_mib=len(V) ** 2 * 4 / 2 ** 20,
                                peak_alloc_mib=peak / 2 ** 20,
                                per_source_s=benchmark.stats.stats.min / len(V))

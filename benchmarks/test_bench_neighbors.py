"""Nearest neighbours 6890 x 6890 at k = 50 (float32): canon (numba + BLAS) vs torch
cdist + argmin vs scipy cKDTree, side by side, results asserted identical.

    PYTHONPATH=. pytest benchmarks/test_bench_neighbors.py --benchmark-group-by=group \
        --benchmark-columns=min,mean,rounds

torch and numba on 2 threads. ``extra_info`` records ``loadavg_1min`` at the start of each
record (the machine is shared) and ``cpu_s_min``, the smallest process CPU time of one call
(all threads).
"""
import os
import time

import numba
import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from canon.matching.neighbors import nearest_neighbors

THREADS = 2
N = M = 6890
K = 50
GROUP = f"nearest neighbours {N}x{M} k={K} float32"


def _embeddings(n, m, seed, spread=1.0, shift=0.0):
    """(A (n, K), B (m, K)) float32 Gaussian clouds, with the thread counts set and the numba
    kernel compiled / loaded from its cache."""
    torch.set_num_threads(THREADS)
    numba.set_num_threads(THREADS)
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, K)).astype(np.float32)
    B = (spread * rng.standard_normal((m, K)) + shift).astype(np.float32)
    nearest_neighbors(A[:8], B[:8])
    return A, B


@pytest.fixture(scope="module")
def data():
    A, B = _embeddings(N, M, 0)
    return A, B, cKDTree(B).query(A)[1]


def _record(benchmark, fn, rounds, warmup=1, group=GROUP):
    benchmark.group = group
    benchmark.extra_info.update(threads=THREADS, loadavg_1min=os.getloadavg()[0])
    cpu = []

    def timed():
        c = time.process_time()
        res = fn()
        cpu.append(time.process_time() - c)
        return res

    res = benchmark.pedantic(timed, rounds=rounds, iterations=1,
                             warmup_rounds=warmup)
    benchmark.extra_info["cpu_s_min"] = min(cpu)
    return res


def test_canon_nearest_neighbors(benchmark, data):
    A, B, ref = data
    got = _record(benchmark, lambda: nearest_neighbors(A, B), rounds=5)
    np.testing.assert_array_equal(got, ref)


def test_torch_cdist_argmin(benchmark, data):
    A, B, ref = data
    At, Bt = torch.from_numpy(A), torch.from_numpy(B)
    got = _record(benchmark, lambda: torch.cdist(At, Bt).argmin(1).numpy(), rounds=3)
    np.testing.assert_array_equal(got, ref)


def test_scipy_ckdtree(benchmark, data):
    A, B, ref = data
    got = _record(benchmark, lambda: cKDTree(B).query(A)[1], rounds=1, warmup=0)
    np.testing.assert_array_equal(got, ref)


# The hub-corrected search (canon.matching.neighbors.csls_neighbors, ``--search csls``) beside the
# plain one and a dense torch version of the same rule, on FAUST_r-sized embeddings.
CN = 5000
CSLS_GROUP = f"search {CN}x{CN} d={K}: nearest neighbours vs CSLS (k = 30)"


@pytest.fixture(scope="module")
def csls_data():
    from canon.matching.neighbors import csls_neighbors

    A, B = _embeddings(CN, CN, 1, spread=0.9, shift=0.1)
    return A, B, csls_neighbors(A, B)


def test_search_nearest_neighbors(benchmark, csls_data):
    A, B, _ = csls_data
    got = _record(benchmark, lambda: nearest_neighbors(A, B), rounds=5, group=CSLS_GROUP)
    np.testing.assert_array_equal(got, cKDTree(B).query(A)[1])


def test_search_csls(benchmark, csls_data):
    from canon.matching.neighbors import csls_neighbors

    A, B, ref = csls_data
    np.testing.assert_array_equal(_record(benchmark, lambda: csls_neighbors(A, B),
                                          rounds=5, group=CSLS_GROUP), ref)


def test_search_csls_torch_dense(benchmark, csls_data):
    """The same rule with torch: the full squared-distance matrix, topk, argmin (float32)."""
    from canon.matching.neighbors import CSLS_K

    A, B, ref = csls_data
    At, Bt = torch.from_numpy(A), torch.from_numpy(B)

    def dense():
        D = torch.cdist(At, Bt).square_()
        r = D.topk(CSLS_K, dim=0, largest=False).values.mean(0)
        return (2 * D - r).argmin(1).numpy()

    got = _record(benchmark, dense, rounds=3, group=CSLS_GROUP)
    assert (got == ref).mean() > 0.999          # float32 rounding of near ties

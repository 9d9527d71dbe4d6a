"""softmap_apply forward + backward: numba kernels vs dense torch, side by side.

    PYTHONPATH=. pytest benchmarks/test_bench_softmap.py --benchmark-group-by=group \
        --benchmark-columns=min,mean,rounds

n = m in {1000, 3000, 6890, 13718}, k = 50, d = 3, float32, torch and numba on 2 threads;
one timed call is forward + backward for all of A, B, F. Each record's ``extra_info`` holds
- ``peak_rss_mb``: how far one forward + backward raises the peak resident set of a fresh
  child process above its baseline after imports and a small warm-up (``VmHWM`` from
  ``/proc/self/status``, Linux; includes inputs and gradients, about 3 n k 4 bytes each;
  torch allocations are invisible to tracemalloc, so RSS it is);
- ``dense_matrix_mb``: n m 4 bytes, the size of S alone;
- ``speedup_vs_dense``: dense min / numba min from this run (numba records only);
- ``cpu_s_min``: the smallest process CPU time of one call (all threads), a figure that a
  busy machine disturbs less than wall time;
- ``loadavg_1min`` at the start of the record: the machine is shared, so read times with it.
Dense at n = 13718 is skipped unless ``SOFTMAP_BENCH_DENSE_BIG=1`` (S alone is 750 MB and
the cdist backward needs several times that). ``SOFTMAP_BENCH_NO_MEMORY=1`` skips the child
processes (about 3 s each).
"""
import json
import os
import subprocess
import sys
import time

import numba
import pytest
import torch

from canon.losses.softmap import softmap_apply, softmap_dense

THREADS = 2
#: CANON_BENCH_SMALL=1: one size only (CI-sized; the direction is still asserted)
SMALL = os.environ.get("CANON_BENCH_SMALL", "") not in ("", "0")
SIZES = [3000] if SMALL else [1000, 3000, 6890, 13718]
K, D = 50, 3
ROUNDS = {1000: 5, 3000: 3, 6890: 2, 13718: 1}
DENSE_BIG = os.environ.get("SOFTMAP_BENCH_DENSE_BIG", "") not in ("", "0")
NO_MEMORY = os.environ.get("SOFTMAP_BENCH_NO_MEMORY", "") not in ("", "0")
_MIN_TIME = {}
_PEAK = {}

_CHILD = r"""
import json, sys
import numba, torch
def hwm_kb():  # peak RSS of this process image (ru_maxrss would include the forking parent's)
    with open("/proc/self/status") as f:
        return int(next(l for l in f if l.startswith("VmHWM")).split()[1])
from canon.losses.softmap import softmap_apply, softmap_dense
torch.set_num_threads({threads}); numba.set_num_threads({threads})
fn = softmap_apply if "{backend}" == "numba" else softmap_dense
def run(n):
    g = torch.Generator().manual_seed(0)
    A, B = (torch.randn(n, {k}, generator=g).requires_grad_() for _ in range(2))
    F = torch.randn(n, {d}, generator=g).requires_grad_()
    out = fn(A, B, F)
    torch.autograd.grad(out, (A, B, F), torch.ones_like(out))
run(64)
base = hwm_kb()
run({n})
peak = hwm_kb()
print(json.dumps({{"peak_rss_mb": (peak - base) / 1024.0}}))
"""


@pytest.fixture(scope="module", autouse=True)
def _threads():
    old = torch.get_num_threads()
    torch.set_num_threads(THREADS)
    numba.set_num_threads(THREADS)
    yield
    torch.set_num_threads(old)


def _inputs(n):
    g = torch.Generator().manual_seed(0)
    A = torch.randn(n, K, generator=g).requires_grad_()
    B = torch.randn(n, K, generator=g).requires_grad_()
    F = torch.randn(n, D, generator=g).requires_grad_()
    return A, B, F


def _peak_rss_mb(backend, n):
    code = _CHILD.format(threads=THREADS, backend=backend, n=n, k=K, d=D)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=dict(os.environ))
    return json.loads(res.stdout.strip().splitlines()[-1])["peak_rss_mb"]


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("backend", ["dense", "numba"])
def test_softmap_fwd_bwd(benchmark, backend, n):
    if backend == "dense" and n > 7000 and not DENSE_BIG:
        pytest.skip("dense at n = 13718 skipped (S alone 750 MB); SOFTMAP_BENCH_DENSE_BIG=1")
    fn = softmap_apply if backend == "numba" else softmap_dense
    A, B, F = _inputs(n)
    G = torch.ones(n, D)
    fn(A[:64], B[:64], F[:64]).sum().backward()  # compile / load the numba cache

    cpu = []

    def step():
        c = time.process_time()
        out = fn(A, B, F)
        grads = torch.autograd.grad(out, (A, B, F), G)
        cpu.append(time.process_time() - c)
        return grads

    benchmark.group = f"softmap fwd+bwd n=m={n} k={K} d={D} float32"
    benchmark.extra_info.update(n=n, k=K, d=D, threads=THREADS,
                                loadavg_1min=os.getloadavg()[0],
                                dense_matrix_mb=n * n * 4 / 2**20)
    benchmark.pedantic(step, rounds=ROUNDS[n], iterations=1, warmup_rounds=0)
    benchmark.extra_info["cpu_s_min"] = min(cpu)
    _MIN_TIME[backend, n] = benchmark.stats.stats.min
    if backend == "numba" and ("dense", n) in _MIN_TIME:
        speedup = _MIN_TIME["dense", n] / _MIN_TIME["numba", n]
        benchmark.extra_info["speedup_vs_dense"] = speedup
        if n >= 3000:       # measured 3.7-6.2x from n = 3000 up (docs/results.md, "Speed")
            assert speedup > 1, f"the streaming soft map is slower than dense at n = {n}"
    if not NO_MEMORY:
        benchmark.extra_info["peak_rss_mb"] = _peak_rss_mb(backend, n)
        if backend == "numba" and ("dense", n) in _PEAK:
            assert benchmark.extra_info["peak_rss_mb"] < _PEAK["dense", n], \
                "the streaming soft map used more memory than the dense one"
        _PEAK[backend, n] = benchmark.extra_info["peak_rss_mb"]

"""Single-level heat (HeatSolver(extrapolate=False), as canon.evaluation.partial uses it) vs exact MMP
on prepared SHREC'16 null shapes, 4 random sources each (docs/partial.md).

    python benchmarks/shrec16_heat_vs_exact.py DATA null_david null_cat null_horse null_wolf
"""
import math, sys, time
import numpy as np
from data_tools.cache import PreparedDataset
from geodesics.solvers import ExactSolver, HeatSolver

ds = PreparedDataset(sys.argv[1])
for name in sys.argv[2:]:
    y = ds.shape(name)
    V, F = y.points.astype(np.float64), y.faces
    rng = np.random.default_rng(0)
    used = np.unique(F)
    src = rng.choice(used, 4, replace=False)
    t = time.perf_counter(); H = HeatSolver(V, F, extrapolate=False); t_fac = time.perf_counter() - t
    t = time.perf_counter(); Dh = H.distances(src); t_h4 = time.perf_counter() - t
    batch = rng.choice(used, 256, replace=False)
    t = time.perf_counter(); H.distances(batch); t_h256 = time.perf_counter() - t
    t = time.perf_counter(); De = ExactSolver(V, F).distances(src); t_e = time.perf_counter() - t
    ok = np.isfinite(De) & (De > 0)
    rel = np.abs(Dh[ok] - De[ok]) / De[ok]
    absu = np.abs(Dh[ok] - De[ok]) * 100 / math.sqrt(y.area)
    near = De[ok] * 100 / math.sqrt(y.area) < 10
    print(f"{name}: finite {np.isfinite(Dh).mean():.3f}, n={y.n} factor {t_fac:.1f} s, heat {t_h256/256*1e3:.1f} ms/source (256 batch), "
          f"exact {t_e/4:.2f} s/source; mean rel err {rel.mean()*100:.2f}%, "
          f"mean abs err {absu.mean():.3f} (x100/sqrt(area)), max abs {absu.max():.3f}, "
          f"within 10 units of the source: mean abs {absu[near].mean():.3f}, rel {rel[near].mean()*100:.2f}%",
          flush=True)

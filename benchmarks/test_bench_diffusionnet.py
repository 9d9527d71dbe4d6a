"""The DiffusionNet backbone's costs, each beside the alternative in the same run.

    PYTHONPATH=. pytest benchmarks/test_bench_diffusionnet.py --benchmark-only

- ``operators``: everything :func:`data_tools.operators.shape_operators` computes for one
  5000-vertex mesh (Laplacian, 128 eigenpairs, outward normals, tangent frames, gradient
  matrices), beside the eigenbasis alone (the part any spectral method pays). The shape is a
  generated torus of exactly 5000 vertices (no dataset needed); with FAUST_r present, one
  of its 5000-vertex humans is timed too. ``extra_info["ratio_to_eigenbasis"]``: the whole
  operator set over the eigenbasis alone.
- ``train_step``: one optimisation step of the ``faust_r_dn`` preset (one pair: X, X_f, Y,
  Y_f at full resolution, the losses on a subsample) beside the PointNet's ``cpu_small``
  step at equal points (one pair, every vertex of the 642-vertex toy shapes in both).
  ``extra_info["ratio_to_pointnet"]`` is the DiffusionNet step over the PointNet step.

Each case asserts that the operators hold the eigenbasis timed beside them (the same
eigenvalues), so the two columns time the same spectral work.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from canon.config import load_config
from canon.training.data import PairSampler
from canon.training.steps import build_network, train_step
from data_tools.cache import PreparedDataset
from data_tools.operators import shape_operators
from data_tools.spectral import mesh_laplacian
from data_tools.spectral import _eigenpairs

K_EIG = 128
_SECONDS: dict = {}


def torus(n_major: int = 100, n_minor: int = 50, R: float = 1.0, r: float = 0.35):
    """A torus grid of n_major x n_minor vertices (5000 by default): V (n, 3) float64,
    F (2n, 3) int64, wound outward."""
    u = np.linspace(0, 2 * np.pi, n_major, endpoint=False)
    v = np.linspace(0, 2 * np.pi, n_minor, endpoint=False)
    U, W = np.meshgrid(u, v, indexing="ij")
    V = np.stack([(R + r * np.cos(W)) * np.cos(U), (R + r * np.cos(W)) * np.sin(U),
                  r * np.sin(W)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    c = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F.astype(np.int64)


def _faust_shape(root):
    from data_tools.io import read_mesh

    files = sorted((root / "off").glob("*.off")) if (root / "off").is_dir() else []
    return read_mesh(files[0])[:2] if files else None


def _meshes(request):
    meshes = {"torus5000": torus()}
    try:
        root = request.getfixturevalue("faust_r_root")
    except pytest.skip.Exception:
        root = None
    if root is not None and (shape := _faust_shape(root)) is not None:
        meshes["faust_r"] = shape
    return meshes


@pytest.mark.parametrize("what", ["eigenbasis", "operators"])
def test_operators(benchmark, request, what):
    for name, (V, F) in _meshes(request).items():
        V = np.asarray(V, np.float64)
        if what == "eigenbasis":
            def run():                    # the same unit-area scaling, then the eigenbasis
                W = V - V.mean(0)
                area = 0.5 * np.linalg.norm(np.cross(W[F[:, 1]] - W[F[:, 0]],
                                                     W[F[:, 2]] - W[F[:, 0]]), axis=1).sum()
                L, M = mesh_laplacian(W / np.sqrt(area), F)
                return _eigenpairs(L, M, K_EIG)
        else:
            def run():
                return shape_operators(V, F, k=K_EIG)
        if name == "torus5000":
            result = benchmark.pedantic(run, rounds=3, iterations=1, warmup_rounds=0)
            seconds = benchmark.stats.stats.mean
        else:                    # the real human: timed once, reported beside
            import time

            t = time.perf_counter()
            result = run()
            seconds = time.perf_counter() - t
        evals = result[0] if what == "eigenbasis" else result.evals
        if ("evals", name) in _SECONDS:
            np.testing.assert_allclose(evals, _SECONDS[("evals", name)], rtol=1e-3, atol=1e-4)
        _SECONDS[("evals", name)] = np.asarray(evals, np.float64)
        _SECONDS[(what, name)] = seconds
        benchmark.extra_info[f"{name}_s"] = round(seconds, 3)
        benchmark.extra_info[f"{name}_vertices"] = int(len(V))
        if what == "operators" and ("eigenbasis", name) in _SECONDS:
            ratio = seconds / _SECONDS[("eigenbasis", name)]
            benchmark.extra_info[f"{name}_ratio_to_eigenbasis"] = round(ratio, 2)


@pytest.mark.parametrize("backbone", ["pointnet", "diffusionnet"])
def test_train_step(benchmark, tiny_dataset, backbone):
    ds = PreparedDataset(tiny_dataset)
    n = ds.shape(ds.splits["train"][0]).n
    cfg = dataclasses.replace(
        load_config("faust_r_dn" if backbone == "diffusionnet" else "cpu_small"),
        batch_size=1, n_points=n, precision="float32")
    torch.manual_seed(0)
    net = build_network(cfg).train()
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    sampler = PairSampler(ds, cfg)
    if sampler.operators is not None:
        sampler.operators.fill(sampler.names, progress=False)
    batches = [sampler.batch(step) for step in range(1, 6)]
    train_step(net, opt, batches[0], cfg, "cpu", torch.float32, cfg.lr)   # warm-up
    it = iter(batches[1:] * 100)

    def step():
        return train_step(net, opt, next(it), cfg, "cpu", torch.float32, cfg.lr)

    benchmark.pedantic(step, rounds=4, iterations=1, warmup_rounds=0)
    _SECONDS[("step", backbone)] = benchmark.stats.stats.mean
    benchmark.extra_info["points"] = n
    if backbone == "diffusionnet" and ("step", "pointnet") in _SECONDS:
        benchmark.extra_info["ratio_to_pointnet"] = round(
            _SECONDS[("step", "diffusionnet")] / _SECONDS[("step", "pointnet")], 2)

"""Training throughput: one optimisation step (sampling + forward + losses + backward + Adam),
before and after the speed options, side by side in the same run.

    PYTHONPATH=. pytest benchmarks/test_bench_train.py --benchmark-only

``baseline``: the step as it was before the speed work: the network in float32 with torch's
``amax`` max-pool, the loss as the three separate term functions (``loss_euc``,
``loss_lin`` x 2, ``loss_comm``: six soft-map passes), the batch built inside the step,
glibc's default allocator. ``tuned``: what ``canon.training.loop`` does now: ``precision: auto``
(bfloat16 autocast only on CPUs with native bfloat16 units), :func:`canon.nets.pointnet.max_pool`
(arg-max kernel, scatter backward), :func:`canon.losses.terms.pair_losses` (each of the three
soft maps applied once to every function the terms need), the batch built ahead by
:class:`canon.training.steps.BatchPrefetcher`, and :func:`canon.training.steps.keep_freed_memory`. The
baseline's two reference pieces are swapped in with ``monkeypatch`` for its cases only. The
allocator setting is process-wide and cannot be undone, so every baseline runs before the
first tuned case (the parametrisation's order). ``extra_info`` holds pairs per second
(``batch_size / mean step time``) and, on the tuned case, the ratio to the baseline of the
same preset in this run. Runs on the tiny prepared dataset (642-vertex shapes; the
3000-point paper subsample then repeats points, which costs the same as distinct ones);
the paper configuration (80 clouds of 3000 points per step) runs two rounds.
"""
import pytest
import torch

import canon.nets.pointnet
import canon.training.steps
from canon.config import load_config
from canon.training.data import PairSampler
from canon.losses.terms import loss_comm, loss_euc, loss_lin, symmetry_fmap, transform_embedding
from canon.nets.pointnet import PointNetSeg
from canon.losses.softmap import softmap_apply
from canon.training.steps import BatchPrefetcher, keep_freed_memory, resolve_precision, train_step
from data_tools.cache import PreparedDataset

_BASELINE_PPS: dict = {}


def _separate_terms(phi_x, phi_xf, phi_y, phi_yf, batch, lam, gam, ridge=1e-6):
    """The total loss as the term functions compute it one by one (6 soft-map passes)."""
    euc = loss_euc(phi_x, phi_y, batch["p_y"], batch["euc_target"], batch["euc_mask"])
    hat_x = transform_embedding(phi_x, symmetry_fmap(phi_x, phi_xf, batch["sym_x"], ridge))
    hat_y = transform_embedding(phi_y, symmetry_fmap(phi_y, phi_yf, batch["sym_y"], ridge))
    lin = (loss_lin(hat_x, phi_xf, batch["p_xf"], batch["lin_target_x"], batch["lin_mask_x"])
           + loss_lin(hat_y, phi_yf, batch["p_yf"], batch["lin_target_y"], batch["lin_mask_y"]))
    comm = loss_comm(phi_x, hat_x, phi_xf, phi_y, hat_y, phi_yf, batch["p_y"])
    return {"loss": euc + lam * lin + gam * comm, "euc": euc, "lin": lin, "comm": comm}


def _stepper(cfg, data, tuned: bool, rounds: int, device="cpu"):
    torch.manual_seed(cfg.seed)
    model = PointNetSeg(k=cfg.k, width=cfg.width, norm=cfg.norm).to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sampler = PairSampler(PreparedDataset(data), cfg)
    dtype = resolve_precision(cfg.precision, torch.device(device)) if tuned else torch.float32
    if tuned:
        keep_freed_memory()
    # warm-up step 1 is not timed; the benchmark's rounds are steps 2 .. rounds + 1
    pre = BatchPrefetcher(sampler, 1, rounds + 1, depth=cfg.prefetch if tuned else 0)
    state = {"step": 0}

    def step():
        state["step"] += 1
        terms = train_step(model, opt, pre.get(state["step"]), cfg, device, dtype, cfg.lr)
        return float(terms["loss"])

    # Warm up the kernels (numba compilation) on a small problem, then one real step.
    a = torch.randn(2, 64, cfg.k, requires_grad=True)
    softmap_apply(a, a.detach() + 0.1, torch.randn(2, 64, 3)).sum().backward()
    step()
    return step, pre, dtype


@pytest.mark.parametrize("preset,rounds,variant", [
    ("cpu_small", 8, "baseline"), ("paper_full", 2, "baseline"),
    ("cpu_small", 8, "tuned"), ("paper_full", 2, "tuned")])
def test_train_step(benchmark, tiny_dataset, monkeypatch, preset, rounds, variant):
    cfg = load_config(preset)
    assert cfg.lam > 0 and cfg.gam > 0, "the baseline's loss assumes the full loss"
    if variant == "baseline":
        monkeypatch.setattr(canon.nets.pointnet, "max_pool", lambda h: h.amax(dim=1, keepdim=True))
        monkeypatch.setattr(canon.training.steps, "pair_losses", _separate_terms)
    step, pre, dtype = _stepper(cfg, tiny_dataset, variant == "tuned", rounds)
    try:
        benchmark.pedantic(step, rounds=rounds, iterations=1)
    finally:
        pre.close()
    pps = cfg.batch_size / benchmark.stats.stats.mean
    info = dict(preset=preset, variant=variant, batch_size=cfg.batch_size,
                n_points=cfg.n_points, width=cfg.width, pairs_per_s=pps,
                network_dtype=str(dtype), threads=torch.get_num_threads())
    if variant == "baseline":
        _BASELINE_PPS[preset] = pps
    elif preset in _BASELINE_PPS:
        info["speedup_vs_baseline"] = pps / _BASELINE_PPS[preset]
    benchmark.extra_info.update(info)

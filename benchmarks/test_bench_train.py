"""Training throughput: one optimisation step (sampling + forward + losses + backward + Adam).

    PYTHONPATH=. pytest benchmarks/test_bench_train.py --benchmark-only

Reports pairs per second in ``extra_info`` (``batch_size / mean step time``). Runs on the
tiny prepared dataset (642-vertex shapes; the 3000-point paper subsample then repeats
points, which costs the same as distinct ones). The paper configuration is heavy on a CPU
(80 clouds of 3000 points per step), so it runs one round.
"""
import pytest
import torch

from canon.config import load_config
from canon.data import PairSampler
from canon.model import PointNetSeg
from canon.softmap import softmap_apply
from canon.train import forward_losses
from data_tools.cache import PreparedDataset


def _stepper(cfg, data, device="cpu"):
    torch.manual_seed(cfg.seed)
    model = PointNetSeg(k=cfg.k, width=cfg.width, norm=cfg.norm).to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sampler = PairSampler(PreparedDataset(data), cfg)
    state = {"step": 0}

    def step():
        state["step"] += 1
        terms = forward_losses(model, sampler.batch(state["step"]), cfg, device)
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        opt.step()
        return float(terms["loss"].detach())

    # Warm up the kernels (numba compilation) on a small problem, not on a full paper step.
    a = torch.randn(2, 64, cfg.k, requires_grad=True)
    softmap_apply(a, a.detach() + 0.1, torch.randn(2, 64, 3)).sum().backward()
    return step


@pytest.mark.parametrize("preset,rounds", [("cpu_small", 5), ("paper_full", 1)])
def test_train_step(benchmark, tiny_dataset, preset, rounds):
    cfg = load_config(preset)
    step = _stepper(cfg, tiny_dataset)
    benchmark.pedantic(step, rounds=rounds, iterations=1)
    mean = benchmark.stats.stats.mean
    benchmark.extra_info.update(preset=preset, batch_size=cfg.batch_size,
                                n_points=cfg.n_points, width=cfg.width,
                                pairs_per_s=cfg.batch_size / mean,
                                threads=torch.get_num_threads())

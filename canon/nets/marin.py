"""The network of the Marin et al. 2020 baseline: a basis PointNet and a descriptor PointNet of
canon's backbone, trained one after the other (the losses, the maps and the method's
description are :mod:`canon.baselines.marin`'s)."""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .inputs import as_points, model_points
from .pointnet import PointNetSeg

ARCH_METHOD = "marin"


class MarinNet(nn.Module):
    """The basis network (k outputs) and the descriptor network (d outputs), both
    :class:`~canon.nets.pointnet.PointNetSeg` of one ``width`` and ``norm``.

    ``stage`` ("basis" or "desc", the config's ``marin_stage``) says which one trains: the
    other one's parameters do not require gradients (and the frozen basis stays in
    ``eval()`` mode in stage "desc"). ``forward(points (b, n, 3))`` is the training pass:
    (Φ (b, n, k), G (b, n, d) or None in stage "basis"). Inference: :meth:`embed`,
    :func:`canon.baselines.marin.matcher`, :func:`canon.baselines.marin.match`.
    """

    pairwise = True   # a map needs both shapes (canon.matching.api.embed refuses this model)

    def __init__(self, k: int = 20, d: int = 40, width: float = 1.0, norm: str = "layer",
                 stage: str = "desc"):
        super().__init__()
        if stage not in ("basis", "desc"):
            raise ValueError(f"stage must be 'basis' or 'desc', got {stage!r}")
        if d < k:
            raise ValueError(f"the descriptor dimension d = {d} must be >= k = {k}: C_est "
                             "solves k x k unknowns from d descriptors")
        self.basis = PointNetSeg(k=k, width=width, norm=norm)
        self.desc = PointNetSeg(k=d, width=width, norm=norm)
        self.k, self.d, self.stage = int(k), int(d), stage
        (self.desc if stage == "basis" else self.basis).requires_grad_(False)

    @classmethod
    def from_config(cls, cfg) -> "MarinNet":
        return cls(k=cfg.k, d=cfg.marin_d, width=cfg.width, norm=cfg.norm,
                   stage=cfg.marin_stage)

    def arch(self) -> dict:
        """What a checkpoint records (the stage is the stored config's ``marin_stage``)."""
        return {"method": ARCH_METHOD, **self.basis.arch(), "d": self.d}

    def train(self, mode: bool = True):
        super().train(mode)
        if self.stage == "desc":
            self.basis.eval()
        return self

    def forward(self, points: torch.Tensor):
        if self.stage == "basis":
            return self.basis(points), None
        with torch.no_grad():
            phi = self.basis(points)
        return phi, self.desc(points)

    @torch.no_grad()
    def embed(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(Φ (n, k), G (n, d)) float32 of a cloud (n, 3) at full resolution, after the input
        normalisation of the training config (as :func:`canon.matching.api.embed`)."""
        p = model_points(self, as_points(points, "points"))
        param = next(self.parameters())
        was_training = self.training
        self.eval()
        try:
            x = torch.from_numpy(p).to(param.device, param.dtype)[None]
            phi, g = self.basis(x)[0], self.desc(x)[0]
        finally:
            self.train(was_training)
        return phi.float().cpu().numpy(), g.float().cpu().numpy()

    def describe(self, oracle: bool = False) -> str:
        how = ("C fitted to the ground truth (oracle: the basis alone)" if oracle else
               "C from the descriptors, C^T A_Y = A_X with A = pinv(Phi) G")
        return (f"Marin et al. 2020 baseline (k = {self.k}, d = {self.d}): "
                f"map_xy[i] = argmin_j |(Phi_X C^T)_i - Phi_Y[j]|, {how}, full resolution")

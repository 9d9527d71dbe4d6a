"""The baseline of Marin, Rakotosaona, Melzi & Ovsjanikov, "Correspondence learning via
linearly-invariant embedding" (NeurIPS 2020), written from the paper's description.

Two PointNets of canon's backbone (:class:`canon.nets.pointnet.PointNetSeg`), trained one after
the other by :mod:`canon.training.loop` (``method: marin``; preset ``marin_cpu``):

1. the *basis* network maps a cloud X (n_x, 3) to Φ_X (n_x, k) (the paper: k = 20);
2. the *descriptor* network maps it to G_X (n_x, d) (the paper: d = 40), trained with the
   basis network frozen.

Direction of every transform (the convention of :func:`canon.losses.terms.symmetry_fmap`): a
(k, k) matrix C_xy acts on the rows of X's embedding and carries them into Y's,

    Φ_X C_xyᵀ ≈ Φ_Y[map_xy]        (map_xy: x_i -> y_{map_xy[i]}, docs/conventions.md),

i.e. C_xyᵀ = Φ_X⁺ Π_XY Φ_Y is the functional map that pulls Y's basis coefficients back to
X's. All least-squares solves are :func:`canon.losses.terms.masked_lstsq` (normal equations in
float64 with the config's relative ``ridge``, 1e-6: the pseudo-inverse up to that ridge).

**Stage 1 (``marin_stage: basis``).** For a training pair, the ground-truth transformation
is the least-squares fit of Φ_Y at the true images (:func:`gt_transform`),

    C_gt = (Φ_X⁺ Φ_Y[gt])ᵀ    over the rows of X that have a ground truth,

and the loss is the coordinate-transfer error of the soft map from the transformed
embedding Φ̂_X = Φ_X C_gtᵀ to Φ_Y, exactly canon's L_euc with Φ̂_X in place of Φ_X
(gradients flow through the solve):

    L_basis = (1/n) Σ_i ‖(S²(Φ̂_X, Φ_Y) P_Y)_i − P_Y[map_xy_gt[i]]‖²,
    S²(A, B)_ij = exp(−‖A_i − B_j‖²) / Σ_l exp(−‖A_i − B_l‖²)      (squared distances).

The paper's soft map uses *squared* distances; canon's (:mod:`canon.losses.softmap`, numba
kernels) uses plain ones, so S² is its own small dense function here (:func:`softmap_sq`,
O(n_x n_y) memory per pair: 1 MiB at 512 points). The target P_Y[map_xy_gt] is canon's
``euc_target`` (full-resolution coordinates of the true images). ``gt``, the true image of
each point of X's subsample *within Y's subsample*, is the subsample point of Y nearest (in
3D, in Y's training frame) to the true image (:func:`subsample_ground_truth`): X and Y are
subsampled independently by :class:`canon.training.data.PairSampler`, so the true image is often
not drawn.

**Stage 2 (``marin_stage: desc``).** The descriptors projected on each basis,

    A_X = Φ_X⁺ G_X (k, d),   A_Y = Φ_Y⁺ G_Y (k, d),

give the transformation by least squares (:func:`desc_transform`): descriptors are
preserved, G_X ≈ G_Y[map_xy], so A_X ≈ C_xyᵀ A_Y and

    C_est = argmin_C ‖Cᵀ A_Y − A_X‖_F = (A_Yᵀ)⁺ A_Xᵀ     (needs d >= k);

the loss is L_desc = ‖C_est − C_gt‖_F² (mean over the pairs), C_gt from the frozen basis
(``marin_desc_loss: fro``, the paper's). ``marin_desc_loss: transfer`` trains the descriptor
network on stage 1's coordinate-transfer loss with C_est in place of C_gt instead (not the
paper's: measured here because the Frobenius loss on the ill-conditioned C_gt of this
budget's bases did not learn; docs/results.md).

**Test (:func:`match`).** Φ and G at full resolution, C_est as above, then
``map_xy[i] = argmin_j ‖(Φ_X C_estᵀ)_i − Φ_Y[j]‖`` (:func:`canon.matching.neighbors.nearest_neighbors`).

Checkpoints are canon's (:func:`canon.matching.api.save_checkpoint`), with ``arch`` =
``{"method": "marin", "k", "d", "width", "norm"}``; :func:`canon.matching.api.load_model` returns a
:class:`MarinNet`, and ``python -m canon.evaluate --checkpoint`` scores it through
:meth:`MarinNet.matcher`. Logged terms: ``loss``; ``euc`` = the transfer error above with
C_gt (stage 1, = ``loss``) or with C_est (stage 2, a diagnostic without gradient).
"""
from __future__ import annotations

import warnings

import numpy as np
import torch

from data_tools.shape import Shape, ground_truth_map

from ..losses.terms import _masked_sq_error, masked_lstsq, transform_embedding
from ..nets.marin import ARCH_METHOD, MarinNet  # noqa: F401  (ARCH_METHOD re-exported)
from ..matching.neighbors import nearest_neighbors



# ----------------------------------------------------------------------------- the maths

def softmap_sq(A: torch.Tensor, B: torch.Tensor, F: torch.Tensor) -> torch.Tensor:
    """S²(A, B) @ F, the soft map of squared distances, formed densely.

    A: (b, n, k), B: (b, m, k), F: (b, m, f) -> (b, n, f). Row i of S² is a distribution over
    B's points, so the result pulls a function F on B back to A's points. ‖A_i‖² is dropped
    from the exponent (a constant per row: the softmax does not change, and no large terms
    cancel).
    """
    logits = 2.0 * A @ B.transpose(1, 2) - B.square().sum(-1).unsqueeze(1)
    return torch.softmax(logits, dim=-1) @ F


def subsample_ground_truth(target: torch.Tensor, p_y: torch.Tensor) -> torch.Tensor:
    """For each point of X's subsample, the point of Y's subsample nearest its true image.

    target: (b, n_x, 3) true images P_Y[map_xy_gt] (canon's ``euc_target``); p_y (b, n_y, 3)
    Y's subsample, in the same frame. Returns (b, n_x) int64 in [0, n_y), on p_y's device.
    """
    idx = [nearest_neighbors(t.detach(), q.detach()) for t, q in zip(target, p_y)]
    return torch.from_numpy(np.stack(idx)).to(p_y.device)


def gt_transform(phi_x: torch.Tensor, phi_y: torch.Tensor, gt: torch.Tensor,
                 mask: torch.Tensor | None = None, ridge: float = 1e-6) -> torch.Tensor:
    """C_gt (b, k, k) with Φ_X C_gtᵀ ≈ Φ_Y[gt]: C_gt = (Φ_X⁺ Φ_Y[gt])ᵀ by least squares.

    phi_x (b, n_x, k), phi_y (b, n_y, k); gt (b, n_x) int64: x_i truly maps to y_{gt[i]};
    mask (b, n_x) bool or None: rows left out of the fit where False (``gt`` is not read
    there). Differentiable in both embeddings.
    """
    index = gt.clamp(min=0).unsqueeze(-1).expand(-1, -1, phi_y.shape[-1])
    return masked_lstsq(phi_x, torch.gather(phi_y, 1, index), mask, ridge).transpose(1, 2)


def desc_transform(phi_x: torch.Tensor, g_x: torch.Tensor, phi_y: torch.Tensor,
                   g_y: torch.Tensor, ridge: float = 1e-6) -> torch.Tensor:
    """C_est (b, k, k) from descriptors: C_estᵀ A_Y ≈ A_X, with A_S = Φ_S⁺ G_S (k, d).

    phi_x (b, n_x, k), g_x (b, n_x, d), phi_y (b, n_y, k), g_y (b, n_y, d). Returns
    C_est = (A_Yᵀ)⁺ A_Xᵀ, the transformation in :func:`gt_transform`'s direction
    (Φ_X C_estᵀ ≈ Φ_Y[map_xy]); exact when G_X = G_Y[map_xy] and Φ_X Cᵀ = Φ_Y[map_xy].
    """
    a_x = masked_lstsq(phi_x, g_x, None, ridge)                 # (b, k, d)
    a_y = masked_lstsq(phi_y, g_y, None, ridge)
    return masked_lstsq(a_y.transpose(1, 2), a_x.transpose(1, 2), None, ridge)


def transfer_loss(phi_x: torch.Tensor, phi_y: torch.Tensor, C_xy: torch.Tensor,
                  p_y: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None
                  ) -> torch.Tensor:
    """(1/n) Σ_i mask_i ‖(S²(Φ_X C_xyᵀ, Φ_Y) P_Y)_i − target_i‖², averaged over the batch.

    phi_x (b, n_x, k), phi_y (b, n_y, k), C_xy (b, k, k), p_y (b, n_y, 3), target
    (b, n_x, 3), mask (b, n_x) bool or None. Stage 1's loss (with C_gt).
    """
    pred = softmap_sq(transform_embedding(phi_x, C_xy), phi_y, p_y)
    return _masked_sq_error(pred, target, mask)


# ----------------------------------------------------------------------------- networks

def matcher(model: MarinNet, oracle: bool = False):
    """A ``map_fn(shape_x, shape_y) -> map_xy`` (n_x,) int64 for
    :func:`canon.evaluation.evaluate.evaluate`, embedding each shape once.

    ``oracle``: C fitted to the full-resolution ground truth
    (:func:`data_tools.shape.ground_truth_map`) instead of the descriptors: how good the
    basis alone is (stage 1's validation error).
    """
    if model.stage == "basis" and not oracle:
        warnings.warn("a stage-'basis' Marin model: its descriptor network is untrained, "
                      "so its maps are meaningless (train stage 'desc' from it)",
                      stacklevel=2)
    cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def embedding(s: Shape):
        if s.name not in cache:
            cache[s.name] = model.embed(s.points)
        return cache[s.name]

    def map_fn(x: Shape, y: Shape) -> np.ndarray:
        (phi_x, g_x), (phi_y, g_y) = embedding(x), embedding(y)
        if oracle:
            gt = ground_truth_map(x, y)
            return _map_from(phi_x, phi_y, transform=lambda a, b: gt_transform(
                a, b, torch.from_numpy(gt)[None], torch.from_numpy(gt >= 0)[None]))
        return _map_from(phi_x, phi_y, g_x, g_y)

    return map_fn


def _map_from(phi_x, phi_y, g_x=None, g_y=None, transform=None) -> np.ndarray:
    """map_xy = NN(Φ_X Cᵀ, Φ_Y) with C = ``transform(Φ_X, Φ_Y)`` or from the descriptors;
    numpy (n, k) / (n, d) inputs, solves in float64."""
    t = [torch.from_numpy(np.asarray(a, np.float64))[None] for a in (phi_x, phi_y)]
    if transform is not None:
        C = transform(*t)
    else:
        gx, gy = (torch.from_numpy(np.asarray(a, np.float64))[None] for a in (g_x, g_y))
        C = desc_transform(t[0], gx, t[1], gy)
    return nearest_neighbors(transform_embedding(t[0], C)[0].numpy(), t[1][0].numpy())


def match(points_x, points_y, model: MarinNet) -> np.ndarray:
    """Pointwise map X -> Y of the Marin baseline, at full resolution.

    points_x (n_x, 3), points_y (n_y, 3) (numpy or torch). Returns ``map_xy`` (n_x,) int64
    in [0, n_y): x_i -> y_{map_xy[i]}, the nearest neighbour of (Φ_X C_estᵀ)_i among Φ_Y's
    rows, C_est from the descriptors (:func:`desc_transform`).
    """
    (phi_x, g_x), (phi_y, g_y) = model.embed(points_x), model.embed(points_y)
    return _map_from(phi_x, phi_y, g_x, g_y)


# ----------------------------------------------------------------------------- training

def forward_losses(model, batch: dict, cfg, device, dtype: torch.dtype = torch.float32) -> dict:
    """The stage's loss for a batch of :class:`canon.training.data.PairSampler` (``p_x``, ``p_y``
    (b, n, 3), ``euc_target`` (b, n, 3), ``euc_mask`` (b, n)), as
    :func:`canon.training.steps.forward_losses` returns canon's: {"loss", "euc", "lin", "comm"}
    (lin = comm = 0). X and Y go through ``model`` (a :class:`MarinNet`, maybe
    DDP-wrapped) in one (2b, n, 3) call; ``dtype`` bfloat16 runs it under autocast.
    """
    b = batch["p_x"].shape[0]
    device = torch.device(device)
    points = torch.cat([batch["p_x"], batch["p_y"]]).to(device, non_blocking=True)
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=dtype == torch.bfloat16):
        phi, g = model(points)
    phi_x, phi_y = phi.float().split(b)
    p_y = batch["p_y"].to(device)
    target = batch["euc_target"].to(device)
    mask = batch["euc_mask"].to(device)
    gt = subsample_ground_truth(target, p_y)
    C_gt = gt_transform(phi_x, phi_y, gt, mask, cfg.ridge)
    zero = phi.new_zeros((), dtype=torch.float32)
    if cfg.marin_stage == "basis":
        euc = transfer_loss(phi_x, phi_y, C_gt, p_y, target, mask)
        return {"loss": euc, "euc": euc, "lin": zero, "comm": zero}
    g_x, g_y = g.float().split(b)
    C_est = desc_transform(phi_x, g_x, phi_y, g_y, cfg.ridge)
    if cfg.marin_desc_loss == "transfer":
        euc = transfer_loss(phi_x.detach(), phi_y.detach(), C_est, p_y, target, mask)
        return {"loss": euc, "euc": euc, "lin": zero, "comm": zero}
    loss = (C_est - C_gt.detach()).square().sum(dim=(1, 2)).mean()
    with torch.no_grad():
        euc = transfer_loss(phi_x, phi_y, C_est, p_y, target, mask)
    return {"loss": loss, "euc": euc, "lin": zero, "comm": zero}

"""Test-time adaptation: a few gradient steps of the network on one pair, without labels.

A model trained on one population (synthetic bodies, say) meets shapes of another at test
time. For a pair (X, Y), a copy of the DiffusionNet is fine-tuned for a few steps on losses
that need no ground truth, then the pair is embedded by the adapted copy and matched by
nearest neighbours as usual; the shipped weights never change. The losses are the
functional-map regularisers of unsupervised matching (Roufosse, Sharma, Ovsjanikov,
"Unsupervised deep learning for structured shape matching", ICCV 2019; the test-time
adaptation of Cao, Roetzer, Bernard, "Unsupervised learning of robust spectral shape
matching", SIGGRAPH 2023), applied to canon's soft maps:

- the soft maps S_XY = S(Φ_X, Φ_Y) and S_YX (:mod:`canon.losses.softmap`: rows are
  distributions over the other shape's points, so S_XY pulls a function on Y back to X);
- their functional maps in each shape's first k Laplace–Beltrami eigenfunctions, both
  shapes scaled to unit area: ``C_XY = Φ̃_X^T M̃_X S_XY Φ̃_Y`` (k, k), taking the
  coefficients of a function on Y to those of its pull-back on X, and ``C_YX`` alike;
- bijectivity ``|C_XY C_YX - I|^2 + |C_YX C_XY - I|^2`` (the two maps invert each other),
  orthogonality ``|C^T C - I|^2`` of each (an area-preserving map), and Laplacian
  commutativity ``|C_XY Λ_Y - Λ_X C_XY|^2`` (an isometry; eigenvalues over the k-th), each
  averaged over the k^2 entries.

All three are met by a symmetric flip as well as by the true map: adaptation sharpens and
repairs the map the network already gives, it does not choose left from right (the
symmetry losses did, in training). Map direction: ``map_xy`` (n_x,), x_i -> y_{map_xy[i]}.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch

from data_tools.operators import cached_operators

from ..losses.softmap import softmap_apply
from ..nets.diffusionnet import TorchOperators, input_features
from ..nets.inputs import as_points, model_points
from .api import _as_faces, is_diffusionnet, target_scale
from .neighbors import nearest_neighbors
from .refine import SpectralBasis, spectral_basis

__all__ = ["AdaptConfig", "fmap_of_softmap", "fmap_losses", "adapt_pair", "adapted_map",
           "describe_adapt"]


@dataclass(frozen=True)
class AdaptConfig:
    """Test-time adaptation settings: ``steps`` Adam steps at rate ``lr`` on the losses
    (weights ``w_bij``, ``w_orth``, ``w_lap``) in ``k`` eigenfunctions of each shape, of the
    last ``blocks`` diffusion blocks and the output layer (0: the output layer alone; the
    blocks before them are run once), with the soft maps between ``points`` random samples
    of each shape (None: every vertex)."""

    steps: int = 60
    lr: float = 3e-3
    k: int = 30
    w_bij: float = 1.0
    w_orth: float = 1.0
    w_lap: float = 1e-3
    blocks: int = 0
    points: int | None = 2000
    seed: int = 0

    def __post_init__(self):
        if self.steps < 0 or self.lr <= 0 or self.k < 2 or self.blocks < 0:
            raise ValueError(f"adaptation needs steps >= 0, lr > 0, k >= 2 and blocks >= 0, "
                             f"got {self}")


def _unit_area(basis: SpectralBasis, k: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(Φ̃ (n, k), m̃ (n,), λ̃ (k,)) of a basis rescaled to unit total area: Φ̃ = Φ sqrt(A),
    m̃ = m / A, λ̃ = λ A, so that Φ̃^T diag(m̃) Φ̃ = I still."""
    area = float(basis.mass.sum())
    evecs = torch.from_numpy(np.ascontiguousarray(basis.evecs[:, :k] * np.sqrt(area), np.float32))
    mass = torch.from_numpy(np.ascontiguousarray(basis.mass / area, np.float32))
    evals = torch.from_numpy(np.ascontiguousarray(basis.evals[:k] * area, np.float32))
    return evecs, mass, evals


def fmap_of_softmap(phi_x: torch.Tensor, phi_y: torch.Tensor, evecs_x: torch.Tensor,
                    mass_x: torch.Tensor, evecs_y: torch.Tensor) -> torch.Tensor:
    """C_XY = Φ_X^T diag(m_X) S(phi_x, phi_y) Φ_Y (k, k): the soft map X -> Y in the two
    bases (coefficients of a function on Y -> those of its pull-back on X).
    phi_x (n_x, d), phi_y (n_y, d) embeddings; evecs_x (n_x, k) M-orthonormal with mass_x
    (n_x,); evecs_y (n_y, k)."""
    pulled = softmap_apply(phi_x, phi_y, evecs_y)                 # (n_x, k): S_XY Φ_Y
    return (evecs_x * mass_x[:, None]).T @ pulled


def fmap_losses(C_xy: torch.Tensor, C_yx: torch.Tensor, evals_x: torch.Tensor,
                evals_y: torch.Tensor) -> dict[str, torch.Tensor]:
    """The unlabelled losses of a pair's functional maps C_xy, C_yx (k, k) (module
    docstring): ``bij``, ``orth``, ``lap`` (each a mean over entries). evals_* (k,), in
    the unit-area scaling of the bases."""
    k = C_xy.shape[0]
    eye = torch.eye(k, dtype=C_xy.dtype)
    scale = torch.maximum(evals_x[-1], evals_y[-1])
    lx, ly = evals_x / scale, evals_y / scale
    return {
        "bij": ((C_xy @ C_yx - eye).square().mean() + (C_yx @ C_xy - eye).square().mean()),
        "orth": ((C_xy.T @ C_xy - eye).square().mean() + (C_yx.T @ C_yx - eye).square().mean()),
        "lap": ((C_xy * (ly[None, :] - lx[:, None])).square().mean()
                + (C_yx * (lx[None, :] - ly[:, None])).square().mean()),
    }


def _network_inputs(model, points, faces, scale):
    """(features (n, c) tensor, TorchOperators) that a DiffusionNet embeds a shape from, as
    :func:`canon.matching.api.embed` builds them."""
    net = getattr(model, "module", model)
    raw = as_points(points, "points")
    faces = _as_faces(faces, len(raw))
    ops = cached_operators(raw, faces, net.k_eig)
    feat = input_features(net.inputs, ops, model_points(model, raw, scale, faces))
    return torch.from_numpy(np.ascontiguousarray(feat, np.float32)), TorchOperators.from_numpy(
        ops, net.k_eig)


def adapt_pair(model, points_x, points_y, faces_x=None, faces_y=None,
               config: AdaptConfig = AdaptConfig(), history: list | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """(Φ_X (n_x, d), Φ_Y (n_y, d)) of the pair X, Y embedded by a copy of ``model`` (a
    DiffusionNet) after ``config.steps`` steps on :func:`fmap_losses`; ``model`` itself is
    not changed. points (n, 3) with faces (m, 3) for meshes, None for point clouds.
    ``history``: a list to append each step's losses to ({name: float})."""
    if not is_diffusionnet(model):
        raise TypeError("test-time adaptation needs a DiffusionNet model (it adapts the "
                        "network on each pair's own operators)")
    px, py = as_points(points_x, "points_x"), as_points(points_y, "points_y")
    feat_x, ops_x = _network_inputs(model, px, faces_x, target_scale(model, py))
    feat_y, ops_y = _network_inputs(model, py, faces_y, None)
    rng = np.random.default_rng(config.seed)
    samples, bases = [], []
    for p, f in ((px, faces_x), (py, faces_y)):
        evecs, mass, evals = _unit_area(spectral_basis(p, _as_faces(f, len(p)), config.k),
                                        config.k)
        idx = (torch.arange(len(p)) if config.points is None or config.points >= len(p)
               else torch.from_numpy(np.sort(rng.choice(len(p), config.points, replace=False))))
        samples.append(idx)
        bases.append((evecs[idx], mass[idx] / mass[idx].sum(), evals))   # integrals on samples
    (ex, mx, lx), (ey, my, ly) = bases
    net = copy.deepcopy(getattr(model, "module", model)).float()
    net.eval()                                   # no dropout: the map of the trained network
    head = _trainable_head(net, config.blocks)
    with torch.no_grad():
        hx, hy = _frozen_prefix(net, config.blocks, feat_x, ops_x), _frozen_prefix(
            net, config.blocks, feat_y, ops_y)
    opt = torch.optim.Adam([q for m in head for q in m.parameters()], lr=config.lr)
    weights = {"bij": config.w_bij, "orth": config.w_orth, "lap": config.w_lap}
    for _ in range(config.steps):
        phi_x = _run_head(head, hx, ops_x)[samples[0]]
        phi_y = _run_head(head, hy, ops_y)[samples[1]]
        terms = fmap_losses(fmap_of_softmap(phi_x, phi_y, ex, mx, ey),
                            fmap_of_softmap(phi_y, phi_x, ey, my, ex), lx, ly)
        loss = sum(weights[n] * v for n, v in terms.items())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if history is not None:
            history.append({n: v.item() for n, v in terms.items()})
    with torch.no_grad():
        return _run_head(head, hx, ops_x).numpy(), _run_head(head, hy, ops_y).numpy()


def _trainable_head(net, blocks: int) -> list:
    """The modules adaptation trains: the last ``blocks`` diffusion blocks, then the output
    layer."""
    blocks = min(blocks, len(net.blocks))
    return [*net.blocks[len(net.blocks) - blocks:], net.last]


def _frozen_prefix(net, blocks: int, features, ops) -> torch.Tensor:
    """The hidden features (n, C) entering the first trained block (run once)."""
    h = net.first(features)
    for block in net.blocks[:len(net.blocks) - min(blocks, len(net.blocks))]:
        h = block(h, ops)
    return h


def _run_head(head: list, h: torch.Tensor, ops) -> torch.Tensor:
    """Φ (n, k) from the frozen prefix's features through the trained blocks and layer."""
    for block in head[:-1]:
        h = block(h, ops)
    return head[-1](h)


def adapted_map(model, points_x, points_y, faces_x=None, faces_y=None,
                config: AdaptConfig = AdaptConfig()) -> np.ndarray:
    """map_xy (n_x,) int64, x_i -> y_{map_xy[i]}: nearest neighbours between the pair's
    embeddings after :func:`adapt_pair`."""
    phi_x, phi_y = adapt_pair(model, points_x, points_y, faces_x, faces_y, config)
    return nearest_neighbors(phi_x, phi_y)


def describe_adapt(config: AdaptConfig) -> str:
    """One line naming the adaptation, for reports."""
    layers = ("the output layer" if config.blocks == 0 else
              f"the last {config.blocks} diffusion block{'s' if config.blocks > 1 else ''} "
              "and the output layer")
    where = "every vertex" if config.points is None else f"{config.points} samples a shape"
    return (f"nearest neighbours in the embedding after test-time adaptation of each pair: "
            f"{config.steps} Adam steps (lr {config.lr:g}) of {layers} on the soft maps' "
            f"functional-map losses in {config.k} eigenfunctions (bijectivity x{config.w_bij:g}, "
            f"orthogonality x{config.w_orth:g}, Laplacian commutativity x{config.w_lap:g}; "
            f"{where})")

"""DiffusionNet (Sharp, Attaiki, Crane, Ovsjanikov, TOG 2022): an intrinsic backbone that
embeds every vertex of a mesh or point cloud into R^k from per-vertex input features and the
shape's operators (:mod:`data_tools.operators`).

    features (n, c_in) ─ linear ─ C ─ [block] × n_blocks ─ linear ─ k

One block, C channels in and out (u (n, C)):

1. learned diffusion, spectral: h = Φ (exp(−λ t_c) ⊙ (Φᵀ M u)), t_c ≥ 0 per channel;
2. spatial gradient features: w = G h (complex (n, C)), b = A w with A = A_re + i A_im a
   learned complex C × C matrix, g = tanh(Re(conj(w) ⊙ b)) — invariant to the choice of
   tangent basis; A_im makes it sensitive to the surface's orientation, so a body and its
   mirror image (conjugate gradients) are told apart;
3. a per-vertex MLP on [u, h, g] (3C → C → C, ReLU), added to u (residual).

Inputs (``inputs``): ``"wks"`` / ``"hks"`` descriptors of the eigenbasis (intrinsic:
invariant to rigid motion and, as the operators are computed at unit area, to scale), or
``"xyz"`` (the normalised coordinates; rotation robustness then comes from augmentation).

A shape's operators travel as a :class:`TorchOperators`; the network embeds one shape per
call (shapes of a batch have different vertex counts).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

# the inputs are torch-free (the NumPy forward, canon.nets.numpy_forward, computes them too)
from data_tools.operators import INPUTS, N_DESCRIPTORS, ShapeOperators, input_features  # noqa: F401

# torch calls its CSR tensors "beta"; matrix-times-dense with autograd, all this uses, works
warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta state")



class _SparseMatmul(torch.autograd.Function):
    """y = A x for a constant sparse CSR A (n, m) and a dense x (m, C) -> (n, C).

    The backward multiplies by ``At``, A's transpose stored once per shape: torch's own
    backward of a CSR product transposes A on every call (a sort of its entries), which
    costs more than the rest of a DiffusionNet training step together."""

    @staticmethod
    def forward(ctx, A, At, x):
        ctx.At = At
        return torch.sparse.mm(A, x)

    @staticmethod
    def backward(ctx, grad):
        return None, None, torch.sparse.mm(ctx.At, grad)


def sparse_matmul(A: torch.Tensor, At: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """A x (A sparse CSR (n, m), At its transpose (m, n), x dense (m, C)), differentiable in x."""
    return _SparseMatmul.apply(A, At, x)


@dataclass
class TorchOperators:
    """One shape's operators as torch tensors: mass (n,), evals (k,), evecs (n, k),
    grad_x / grad_y (n, n) sparse CSR float32 (the real and imaginary parts of the tangent
    gradient; the mirror image has grad_y negated) and their transposes grad_xt / grad_yt
    (for the backward pass)."""

    mass: torch.Tensor
    evals: torch.Tensor
    evecs: torch.Tensor
    grad_x: torch.Tensor
    grad_y: torch.Tensor
    grad_xt: torch.Tensor
    grad_yt: torch.Tensor

    @classmethod
    def from_numpy(cls, ops: ShapeOperators, k: int | None = None) -> "TorchOperators":
        """From :class:`data_tools.operators.ShapeOperators`, keeping the first ``k``
        eigenpairs (all when None)."""
        k = ops.k if k is None else int(k)
        if k > ops.k:
            raise ValueError(f"the operators hold {ops.k} eigenpairs, the network needs {k}")

        def csr(M):
            M = M.tocsr()
            return torch.sparse_csr_tensor(torch.from_numpy(M.indptr.astype(np.int64)),
                                           torch.from_numpy(M.indices.astype(np.int64)),
                                           torch.from_numpy(M.data.astype(np.float32)),
                                           size=M.shape, check_invariants=False)

        return cls(torch.from_numpy(np.ascontiguousarray(ops.mass, np.float32)),
                   torch.from_numpy(np.ascontiguousarray(ops.evals[:k], np.float32)),
                   torch.from_numpy(np.ascontiguousarray(ops.evecs[:, :k], np.float32)),
                   csr(ops.grad_x), csr(ops.grad_y), csr(ops.grad_x.T), csr(ops.grad_y.T))

    def mirrored(self) -> "TorchOperators":
        """The mirror image's operators (conjugate gradient)."""
        return TorchOperators(self.mass, self.evals, self.evecs, self.grad_x, -self.grad_y,
                              self.grad_xt, -self.grad_yt)

    def to(self, device) -> "TorchOperators":
        return TorchOperators(*(t.to(device) for t in (
            self.mass, self.evals, self.evecs, self.grad_x, self.grad_y, self.grad_xt,
            self.grad_yt)))


def spectral_diffusion(u: torch.Tensor, ops: TorchOperators, t: torch.Tensor) -> torch.Tensor:
    """Heat diffusion of each channel for its own time, in the truncated eigenbasis:
    u (n, C), t (C,) ≥ 0 -> Φ (exp(−λ t) ⊙ (Φᵀ M u)) (n, C)."""
    coef = ops.evecs.T @ (ops.mass[:, None] * u)                          # (k, C)
    return ops.evecs @ (torch.exp(-ops.evals[:, None] * t[None, :]) * coef)


class DiffusionBlock(nn.Module):
    """One residual block (module docstring): diffusion, gradient features, MLP."""

    def __init__(self, c: int, dropout: float = 0.0):
        super().__init__()
        self.time = nn.Parameter(torch.zeros(c))
        self.a_re = nn.Linear(c, c, bias=False)
        self.a_im = nn.Linear(c, c, bias=False)
        self.mlp = nn.Sequential(nn.Linear(3 * c, c), nn.ReLU(), nn.Dropout(dropout),
                                 nn.Linear(c, c))

    def diffusion_times(self) -> torch.Tensor:
        """(C,) the diffusion times used, the parameters clamped at 0."""
        return self.time.clamp(min=0.0)

    def gradient_features(self, h: torch.Tensor, ops: TorchOperators) -> torch.Tensor:
        """g = tanh(Re(conj(w) ⊙ A w)), w = G h: (n, C) -> (n, C)."""
        wx = sparse_matmul(ops.grad_x, ops.grad_xt, h)
        wy = sparse_matmul(ops.grad_y, ops.grad_yt, h)
        bx = self.a_re(wx) - self.a_im(wy)
        by = self.a_re(wy) + self.a_im(wx)
        return torch.tanh(wx * bx + wy * by)

    def forward(self, u: torch.Tensor, ops: TorchOperators) -> torch.Tensor:
        h = spectral_diffusion(u, ops, self.diffusion_times())
        g = self.gradient_features(h, ops)
        return u + self.mlp(torch.cat([u, h, g], dim=1))


class DiffusionNet(nn.Module):
    """features (n, c_in) + operators -> Φ (n, k) (module docstring).

    ``width`` C (the paper's correspondence experiments: 128), ``blocks`` (4), ``inputs``
    one of :data:`INPUTS`, ``k_eig`` the eigenpairs the diffusion uses (128).
    """

    backbone = "diffusionnet"

    def __init__(self, k: int = 50, width: int = 128, blocks: int = 4, inputs: str = "wks",
                 k_eig: int = 128, dropout: float = 0.0):
        super().__init__()
        if inputs not in INPUTS:
            raise ValueError(f"inputs must be one of {INPUTS}, got {inputs!r}")
        self.k, self.width, self.n_blocks = int(k), int(width), int(blocks)
        self.inputs, self.k_eig, self.dropout = inputs, int(k_eig), float(dropout)
        self.first = nn.Linear(N_DESCRIPTORS[inputs], self.width)
        self.blocks = nn.ModuleList(DiffusionBlock(self.width, dropout) for _ in range(blocks))
        self.last = nn.Linear(self.width, self.k)

    def arch(self) -> dict:
        """The constructor's arguments plus ``backbone``: what a checkpoint records."""
        return {"backbone": self.backbone, "k": self.k, "width": self.width,
                "blocks": self.n_blocks, "inputs": self.inputs, "k_eig": self.k_eig,
                "dropout": self.dropout}

    def forward(self, features: torch.Tensor, ops: TorchOperators) -> torch.Tensor:
        """features (n, c_in) float32, ``ops`` of the same shape -> Φ (n, k)."""
        h = self.first(features)
        for block in self.blocks:
            h = block(h, ops)
        return self.last(h)

"""The flip, the symmetry functional map and the three losses of the paper.

Conventions are those of ``docs/conventions.md``: rows are points, Φ_X is (n_x, k),
``sym`` is an index array over X's points (``-1`` = no counterpart), and X_f has X's
indexing (point j of X_f is the mirror of x_j), so ``sym`` is also the map X -> X_f.
Every function takes a leading batch axis b (one row per pair) and soft maps are only ever
applied to a few functions, through :func:`canon.losses.softmap.softmap_apply`.

Reduction. The paper writes sums over points; here every term is the paper's sum divided
by n, the number of points of X in the (sub)sample, then averaged over the pairs of the batch:

- ``loss_euc`` = (1/n) Σ_i ‖(S_XY P_Y)_i − target_i‖²    (a mean over points),
- ``loss_lin`` = (1/n) Σ_i ‖(S(Φ̂_X, Φ_Xf) P_Xf)_i − target_i‖²  per shape (X and Y added),
- ``loss_comm`` = (1/n) ‖S_XY(Σ_Y P_Y) − Σ_X(S_XY P_Y)‖_F    (the norm itself is not squared).

All three share one factor 1/n, so the total is exactly the paper's objective scaled by 1/n:
λ and γ keep the paper's meaning (at the paper's n = 3000), and since Adam's steps do not
depend on a constant scale of the loss, neither does the learning rate. Rows without ground
truth (``-1``) contribute zero but still count in n, which keeps that equivalence.
"""
from __future__ import annotations

import torch

from .softmap import softmap_apply


# ----------------------------------------------------------------------------- flip

def flip(points: torch.Tensor, axis: int = 0, centroid: torch.Tensor | None = None) -> torch.Tensor:
    """Reflect a shape through the plane through its centroid normal to ``axis``.

    points: (..., n, 3); centroid: (..., 1, 3) or None (the mean of ``points``).
    Returns P_Xf (..., n, 3) = (P_X − c) * [−1, 1, 1] (for axis 0), in X's point order. Pass
    the subsample's centroid to flip full-resolution coordinates into the same frame.
    """
    if centroid is None:
        centroid = points.mean(dim=-2, keepdim=True)
    sign = torch.ones(3, dtype=points.dtype, device=points.device)
    sign[axis] = -1
    return (points - centroid) * sign


# ----------------------------------------------------------------------------- C_XXf

def _gather_rows(F: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """F (b, n, d), index (b, m) in [0, n) -> F[index] (b, m, d)."""
    return torch.gather(F, 1, index.unsqueeze(-1).expand(-1, -1, F.shape[-1]))


def masked_lstsq(A: torch.Tensor, B: torch.Tensor, mask: torch.Tensor | None = None,
                 ridge: float = 1e-6) -> torch.Tensor:
    """The least-squares solution X = A⁺ B of A X ≈ B over the rows where ``mask`` is True.

    A: (b, n, k), B: (b, n, d), mask: (b, n) bool or None (every row). Returns X (b, k, d)
    in A's dtype, minimising Σ_i mask_i ‖A_i X − B_i‖².

    Solved through the normal equations (Aᵀ W A + ε I) X = Aᵀ W B in float64, with W the 0/1
    row mask and ε = ``ridge`` · tr(Aᵀ W A)/k (+ a tiny floor): differentiable, batched, and
    stable when A is rank-deficient early in training; with ``ridge`` = 0 and full-rank A it
    is the exact pseudo-inverse solution.
    """
    k = A.shape[-1]
    A64 = A.to(torch.float64)
    WA = A64 if mask is None else mask.to(torch.float64).unsqueeze(-1) * A64
    G = A64.transpose(1, 2) @ WA                                # (b, k, k)
    R = WA.transpose(1, 2) @ B.to(torch.float64)                # (b, k, d)
    eps = ridge * G.diagonal(dim1=1, dim2=2).sum(-1) / k + 1e-12
    G = G + eps[:, None, None] * torch.eye(k, dtype=G.dtype, device=G.device)
    return torch.linalg.solve(G, R).to(A.dtype)


def symmetry_fmap(phi_x: torch.Tensor, phi_xf: torch.Tensor, sym: torch.Tensor,
                  ridge: float = 1e-6) -> torch.Tensor:
    """The symmetry functional map C_XXf = (Φ_X⁺ Π_sym Φ_Xf)ᵀ, by least squares.

    phi_x, phi_xf: (b, n, k) embeddings of X and X_f; sym: (b, n) int64, the map X -> X_f
    (``-1`` where the counterpart is missing: those rows are left out of the fit).
    Returns C_xxf (b, k, k) with Φ_X C_xxfᵀ ≈ Φ_Xf[sym] on the fitted rows, solved by
    :func:`masked_lstsq` (normal equations in float64, relative ``ridge``).
    """
    target = _gather_rows(phi_xf, sym.clamp(min=0))              # Π_sym Φ_Xf (b, n, k)
    return masked_lstsq(phi_x, target, sym >= 0, ridge).transpose(1, 2)


def transform_embedding(phi_x: torch.Tensor, C_xxf: torch.Tensor) -> torch.Tensor:
    """Φ̂_X = Φ_X C_XXfᵀ. phi_x (b, n, k), C_xxf (b, k, k) -> (b, n, k), comparable to Φ_Xf."""
    return phi_x @ C_xxf.transpose(1, 2)


# ----------------------------------------------------------------------------- losses

def _masked_sq_error(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None):
    """(1/n) Σ_i mask_i ‖pred_i − target_i‖², averaged over the batch. pred, target (b, n, d)."""
    err = (pred - target).square().sum(-1)                      # (b, n)
    if mask is not None:
        err = err * mask.to(err.dtype)
    return err.mean()


def loss_euc(phi_x: torch.Tensor, phi_y: torch.Tensor, p_y: torch.Tensor,
             target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Euclidean embedding loss of pairs X -> Y.

    phi_x (b, n_x, k), phi_y (b, n_y, k); p_y (b, n_y, 3) the coordinates of Y's points;
    target (b, n_x, 3) = P_Y[map_xy_gt] (full-resolution coordinates of the true images);
    mask (b, n_x) bool, False where x_i has no ground truth. The soft map S_XY = S(Φ_X, Φ_Y)
    goes X -> Y (pulls Y's coordinates back to X). Returns a scalar.
    """
    return _masked_sq_error(softmap_apply(phi_x, phi_y, p_y), target, mask)


def loss_lin(phi_x_hat: torch.Tensor, phi_xf: torch.Tensor, p_xf: torch.Tensor,
             target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Linear-invariance loss of one shape (call it for X and for Y and add).

    phi_x_hat (b, n, k) = Φ̂_X (see :func:`transform_embedding`); phi_xf (b, n, k) = Φ_Xf;
    p_xf (b, n, 3) the coordinates of X_f; target (b, n, 3) = P_Xf[sym_x] at full
    resolution; mask (b, n) bool, False where sym_x = −1. The soft map S(Φ̂_X, Φ_Xf) goes
    X -> X_f. Returns a scalar.
    """
    return _masked_sq_error(softmap_apply(phi_x_hat, phi_xf, p_xf), target, mask)


def loss_comm(phi_x: torch.Tensor, phi_x_hat: torch.Tensor, phi_xf: torch.Tensor,
              phi_y: torch.Tensor, phi_y_hat: torch.Tensor, phi_yf: torch.Tensor,
              p_y: torch.Tensor) -> torch.Tensor:
    """Symmetry-commutativity loss σ_Y ∘ T_XY = T_XY ∘ σ_X, evaluated on P_Y.

    With S_XY = S(Φ_X, Φ_Y) (X -> Y), Σ_X = S(Φ̂_X, Φ_Xf) read as a soft self-map of X
    (X_f has X's indexing) and Σ_Y = S(Φ̂_Y, Φ_Yf) likewise:

        (1/n_x) ‖S_XY (Σ_Y P_Y) − Σ_X (S_XY P_Y)‖_F,

    the paper's ‖S_YfY S_XY − S_XY S_XfX‖ applied to Y's coordinate functions, never
    forming an n × n matrix. phi_* (b, n_*, k); p_y (b, n_y, 3). Returns a scalar: the
    mean over the batch of each pair's value.
    """
    s_p = softmap_apply(phi_x, phi_y, p_y)                              # S_XY P_Y (b, n_x, 3)
    lhs = softmap_apply(phi_x, phi_y, softmap_apply(phi_y_hat, phi_yf, p_y))
    rhs = softmap_apply(phi_x_hat, phi_xf, s_p)
    return _comm_norm(lhs, rhs)


def _comm_norm(lhs: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    """(1/n) ‖lhs − rhs‖_F per pair, averaged over the batch. lhs, rhs (b, n, 3)."""
    sq = (lhs - rhs).square().sum(dim=(1, 2))
    # sqrt'(0) = inf: the floor keeps the gradient finite when both maps commute exactly.
    return (torch.sqrt(sq + 1e-20) / lhs.shape[1]).mean()


# ----------------------------------------------------------------------------- the total

def _softmap_many(A: torch.Tensor, B: torch.Tensor, *fs: torch.Tensor) -> list[torch.Tensor]:
    """[S(A, B) F for F in fs] from one soft-map pass: the functions are stacked as columns.

    A (b, n, k), B (b, m, k), each F (b, m, d_i) -> a list of (b, n, d_i). The cost of a pass
    is the n × m distances in k dimensions; the extra columns are almost free.
    """
    out = softmap_apply(A, B, torch.cat(fs, dim=-1))
    return list(out.split([f.shape[-1] for f in fs], dim=-1))


def pair_losses(phi_x, phi_xf, phi_y, phi_yf, batch: dict, lam: float, gam: float,
                ridge: float = 1e-6) -> dict:
    """All terms for a batch of pairs, each soft map computed once.

    phi_x, phi_y (b, n, k): embeddings of X and Y; phi_xf, phi_yf (b, n, k) of X_f, Y_f
    (may be None when lam = gam = 0). ``batch`` holds (see :class:`canon.training.data.PairBatch`):
    ``p_y`` (b, n, 3); ``euc_target`` (b, n, 3), ``euc_mask`` (b, n); for each shape s in
    x, y: ``p_{s}f`` (b, n, 3), ``sym_{s}`` (b, n) int64 (within the subsample, −1 = none),
    ``lin_target_{s}`` (b, n, 3), ``lin_mask_{s}`` (b, n).
    Returns {"loss", "euc", "lin", "comm"} scalars; lin / comm are 0 when their weight is 0.

    The value (and, up to rounding, the gradient) is that of :func:`loss_euc`, :func:`loss_lin`
    and :func:`loss_comm` added with their weights, but the three distinct soft maps
    S_XY = S(Φ_X, Φ_Y), Σ_Y = S(Φ̂_Y, Φ_Yf) and Σ_X = S(Φ̂_X, Φ_Xf) are each applied once,
    to every function the terms need (the separate calls would make 6 passes):

        Σ_Y [P_Yf | P_Y]        -> L_lin(Y)'s prediction, Σ_Y P_Y
        S_XY [P_Y | Σ_Y P_Y]    -> L_euc's prediction S_XY P_Y, comm's S_XY Σ_Y P_Y
        Σ_X [P_Xf | S_XY P_Y]   -> L_lin(X)'s prediction, comm's Σ_X S_XY P_Y
    """
    zero = phi_x.new_zeros(())
    p_y = batch["p_y"]
    if not (lam > 0 or gam > 0):
        euc = loss_euc(phi_x, phi_y, p_y, batch["euc_target"], batch["euc_mask"])
        return {"loss": euc, "euc": euc, "lin": zero, "comm": zero}
    phi_x_hat = transform_embedding(phi_x, symmetry_fmap(phi_x, phi_xf, batch["sym_x"], ridge))
    phi_y_hat = transform_embedding(phi_y, symmetry_fmap(phi_y, phi_yf, batch["sym_y"], ridge))
    lin = comm = zero
    # One path for every (λ, γ): a term with weight 0 only leaves its extra columns unused.
    lin_y, sig_y_p = _softmap_many(phi_y_hat, phi_yf, batch["p_yf"], p_y)
    s_p, lhs = _softmap_many(phi_x, phi_y, p_y, sig_y_p)
    lin_x, rhs = _softmap_many(phi_x_hat, phi_xf, batch["p_xf"], s_p)
    euc = _masked_sq_error(s_p, batch["euc_target"], batch["euc_mask"])
    if lam > 0:
        lin = (_masked_sq_error(lin_x, batch["lin_target_x"], batch["lin_mask_x"])
               + _masked_sq_error(lin_y, batch["lin_target_y"], batch["lin_mask_y"]))
    if gam > 0:
        comm = _comm_norm(lhs, rhs)
    return {"loss": euc + lam * lin + gam * comm, "euc": euc, "lin": lin, "comm": comm}

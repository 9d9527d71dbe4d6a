"""Soft maps applied to functions: S(A, B) @ F without forming the n x m matrix S.

S(A, B)_ij = exp(-|A_i - B_j|_2) / sum_l exp(-|A_i - B_l|_2)   (Euclidean, not squared).

Row i of S is a probability distribution over the rows of B, so ``softmap_apply(A, B, F)``
pulls a function F on B's points back to A's points, like Pi_XY F for a pointwise map
(docs/conventions.md). On CPU tensors the work is done by numba kernels
(:mod:`canon._kernels.softmap`) that stream over blocks of rows of A, one parallel region
per pass: scratch is O(threads x block x m), autograd keeps only the output and one
log-sum-exp per row, and the backward pass recomputes S block by block. On CUDA tensors the
dense torch reference is used.

The distance is not differentiable where A_i == B_j; the gradient takes the zero subgradient
there (every pair with d_ij < ``DIST_EPS`` contributes nothing through d_ij).
"""
from __future__ import annotations

import numpy as np
import torch

DIST_EPS = 1e-12

_BACKENDS = ("auto", "numba", "dense")
# Rows of A per block of each thread: about this many elements per r x m scratch buffer
# (one per thread in the forward pass, two in the backward pass: 4 MiB each in float32),
# and never fewer than _MIN_BLOCK rows so that the BLAS products stay efficient (measured:
# 2^18 .. 2^21 are within 10 % of each other at n = 3000 and 6890).
_BLOCK_ELEMENTS = 1 << 20
_MIN_BLOCK = 32
_MAX_BLOCK = 1024


def softmap_dense(A, B, F, eps=DIST_EPS):
    """S(A, B) @ F with S formed densely (torch; reference and CUDA path).

    A: (..., n, k), B: (..., m, k), F: (..., m, d) tensors of one float dtype
    -> (..., n, d). Memory O(n m). Distances below ``eps`` get zero gradient.
    """
    D = torch.cdist(A, B)
    if D.requires_grad:
        Dd = D.detach()
        D = torch.where(Dd < eps, Dd, D)
    return torch.softmax(-D, dim=-1) @ F


def softmap_apply(A, B, F, *, backend="auto", check_finite=True):
    """S(A, B) @ F, differentiable with respect to A, B and F, never forming S.

    A: (n, k) or (b, n, k), B: (m, k) or (b, m, k), F: (m, d) or (b, m, d): torch tensors,
    all float32 or all float64, on one device -> (n, d) or (b, n, d), same dtype.

    backend: "auto" (numba on CPU, dense torch on CUDA), "numba" (CPU only) or "dense"
    (:func:`softmap_dense`, O(n m) memory). check_finite: reject NaN / inf inputs
    (one pass over the inputs; on CUDA it synchronises).
    Raises ValueError (shapes, dtypes, devices, empty or non-finite input, backend) or
    TypeError (not tensors).
    """
    _validate(A, B, F, backend, check_finite)
    if backend == "dense" or (backend == "auto" and A.is_cuda):
        return softmap_dense(A, B, F)
    if A.is_cuda:
        raise ValueError("softmap_apply: backend='numba' needs CPU tensors; got CUDA")
    return _SoftmapNumba.apply(A.contiguous(), B.contiguous(), F.contiguous())


def _validate(A, B, F, backend, check_finite):
    if backend not in _BACKENDS:
        raise ValueError(f"softmap_apply: backend must be one of {_BACKENDS}, got {backend!r}")
    for name, X in (("A", A), ("B", B), ("F", F)):
        if not isinstance(X, torch.Tensor):
            raise TypeError(f"softmap_apply: {name} must be a torch.Tensor, got {type(X).__name__}")
        if X.dtype not in (torch.float32, torch.float64):
            raise ValueError(f"softmap_apply: {name} must be float32 or float64, got {X.dtype}")
        if X.dim() not in (2, 3):
            raise ValueError(f"softmap_apply: {name} must be 2-D or batched 3-D, got shape "
                             f"{tuple(X.shape)}")
    if not (A.dtype == B.dtype == F.dtype):
        raise ValueError(f"softmap_apply: A, B, F must share a dtype, got {A.dtype}, {B.dtype}, "
                         f"{F.dtype}")
    if not (A.device == B.device == F.device):
        raise ValueError(f"softmap_apply: A, B, F must share a device, got {A.device}, "
                         f"{B.device}, {F.device}")
    if not (A.dim() == B.dim() == F.dim()):
        raise ValueError(f"softmap_apply: A, B, F must all be 2-D or all 3-D, got shapes "
                         f"{tuple(A.shape)}, {tuple(B.shape)}, {tuple(F.shape)}")
    if A.dim() == 3 and not (A.shape[0] == B.shape[0] == F.shape[0]):
        raise ValueError(f"softmap_apply: batch sizes differ: {tuple(A.shape)}, "
                         f"{tuple(B.shape)}, {tuple(F.shape)}")
    if A.shape[-1] != B.shape[-1]:
        raise ValueError(f"softmap_apply: A (..., n, k) and B (..., m, k) differ in k: "
                         f"{tuple(A.shape)} vs {tuple(B.shape)}")
    if F.shape[-2] != B.shape[-2]:
        raise ValueError(f"softmap_apply: F (..., m, d) must have B's m rows: F "
                         f"{tuple(F.shape)} vs B {tuple(B.shape)}")
    if min(A.shape) == 0 or min(B.shape) == 0 or min(F.shape) == 0:
        raise ValueError(f"softmap_apply: empty input: A {tuple(A.shape)}, B {tuple(B.shape)}, "
                         f"F {tuple(F.shape)}")
    if check_finite:
        for name, X in (("A", A), ("B", B), ("F", F)):
            # numpy on CPU: a torch reduction would wake torch's thread pool for nothing.
            ok = (np.isfinite(X.detach().numpy()).all() if not X.is_cuda
                  else bool(torch.isfinite(X).all()))
            if not ok:
                raise ValueError(f"softmap_apply: {name} has NaN or infinite entries")


def _block_rows(m):
    return int(min(_MAX_BLOCK, max(_MIN_BLOCK, _BLOCK_ELEMENTS // m)))


# Everything outside the kernels is O((n + m) k) bookkeeping, done in numpy.
def _prepare(A, B):
    """Centre A and B on B's mean (distances do not change; the products lose fewer digits).

    A: (n, k), B: (m, k) numpy -> Ac, Bc, BcT (contiguous, same dtype), a2 (n,), b2 (m,).
    """
    c = B.mean(axis=0, dtype=np.float64).astype(A.dtype)
    Ac = np.ascontiguousarray(A - c)
    Bc = np.ascontiguousarray(B - c)
    return Ac, Bc, np.ascontiguousarray(Bc.T), np.einsum("ij,ij->i", Ac, Ac), \
        np.einsum("ij,ij->i", Bc, Bc)


def _threads(n):
    import numba

    return max(1, min(numba.get_num_threads(), n))


def _forward_one(A, B, F):
    """A: (n, k), B: (m, k), F: (m, d) contiguous CPU tensors -> out (n, d), lse (n,)."""
    # numba, with its import and kernel-cache load, only once a soft map is computed
    from .._kernels import softmap as K
    from .._kernels._blas import single_threaded_blas

    An, Bn, Fn = (X.detach().numpy() for X in (A, B, F))
    n, m = An.shape[0], Bn.shape[0]
    dt = An.dtype
    Ac, Bc, BcT, a2, b2 = _prepare(An, Bn)
    FT = np.ascontiguousarray(Fn.T)
    out = np.empty((n, Fn.shape[1]), dtype=dt)
    lse = np.empty(n, dtype=dt)
    nt = _threads(n)
    Pbuf = np.empty((nt, min(_block_rows(m), -(-n // nt)), m), dtype=dt)
    with single_threaded_blas():
        K.forward(Ac, Bc, BcT, a2, b2, FT, dt.type(K.TAU[dt]), Pbuf, out, lse)
    return torch.from_numpy(out), torch.from_numpy(lse)


def _backward_one(A, B, F, out, lse, G, need_a, need_b, need_f):
    """Gradients for one (unbatched) soft map; returns (dA, dB, dF), None where not needed."""
    # numba, with its import and kernel-cache load, only once a soft map is computed
    from .._kernels import softmap as K
    from .._kernels._blas import single_threaded_blas

    An, Bn, Fn, Gn = (X.detach().numpy() for X in (A, B, F, G))
    n, m = An.shape[0], Bn.shape[0]
    k, d = An.shape[1], Fn.shape[1]
    dt = An.dtype
    Ac, Bc, BcT, a2, b2 = _prepare(An, Bn)
    FT = np.ascontiguousarray(Fn.T)
    go = np.einsum("ij,ij->i", Gn, out.detach().numpy())
    nt = _threads(n)
    r = min(_block_rows(m), -(-n // nt))
    Pbuf = np.empty((nt, r, m), dtype=dt)
    Wbuf = np.empty((nt, r, m), dtype=dt)
    Sbuf = np.empty((nt, m), dtype=dt)
    tmp_a = np.empty((nt, r, k), dtype=dt)
    tmp_b = np.empty((nt, m if need_b else 0, k), dtype=dt)
    dA = np.empty((n, k), dtype=dt)
    acc = np.zeros((nt, d + 1, m), dtype=dt)
    dB = np.zeros((nt, m, k), dtype=dt)
    with single_threaded_blas():
        K.backward(Ac, Bc, BcT, a2, b2, FT, Gn, go, lse.detach().numpy(), dt.type(K.TAU[dt]),
                   dt.type(DIST_EPS * DIST_EPS), bool(need_a), bool(need_b), Pbuf, Wbuf, Sbuf,
                   tmp_a, tmp_b, dA, acc, dB)
    tot = acc.sum(axis=0)
    dA = torch.from_numpy(dA) if need_a else None
    dB = torch.from_numpy(dB.sum(axis=0) + tot[d][:, None] * Bc) if need_b else None
    dF = torch.from_numpy(np.ascontiguousarray(tot[:d].T)) if need_f else None
    return dA, dB, dF


class _SoftmapNumba(torch.autograd.Function):
    """S(A, B) @ F on CPU by the numba kernels; saves Out and one lse per row."""

    @staticmethod
    def forward(ctx, A, B, F):
        with torch.no_grad():
            Ad, Bd, Fd = A.detach(), B.detach(), F.detach()
            if A.dim() == 2:
                out, lse = _forward_one(Ad, Bd, Fd)
            else:
                pairs = [_forward_one(Ad[i], Bd[i], Fd[i]) for i in range(A.shape[0])]
                out = torch.stack([p[0] for p in pairs])
                lse = torch.stack([p[1] for p in pairs])
        ctx.save_for_backward(A, B, F, out, lse)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, G):
        A, B, F, out, lse = ctx.saved_tensors
        need_a, need_b, need_f = ctx.needs_input_grad[:3]
        if not (need_a or need_b or need_f):
            return None, None, None
        G = G.contiguous()
        if A.dim() == 2:
            return _backward_one(A, B, F, out, lse, G, need_a, need_b, need_f)
        parts = [_backward_one(A[i], B[i], F[i], out[i], lse[i], G[i], need_a, need_b, need_f)
                 for i in range(A.shape[0])]
        return tuple(torch.stack([p[t] for p in parts]) if parts[0][t] is not None else None
                     for t in range(3))

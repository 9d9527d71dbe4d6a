"""The embedding network f_θ: a PointNet segmentation backbone, points -> R^k per point.

Architecture (``docs/conventions.md``; widths before the multiplier)::

    P (b, n, 3) ─ 64 ─ 64 ──────────────────────┬─ local (b, n, 64)
                         └─ 64 ─ 128 ─ 1024 ─ max over n ─ global (b, 1024)
    [local | global] (b, n, 1088) ─ 512 ─ 256 ─ 128 ─ k   (last layer linear)

Every hidden layer is Linear -> norm -> ReLU, applied per point (a shared MLP).

Choices, and why:

- **No T-Nets.** The input T-Net of PointNet predicts a rotation to canonicalise the cloud;
  here the training data are augmented with rotations and both shapes of a pair are seen in
  the same frame at test time, and the paper (like the works it follows) uses the plain
  segmentation network. The feature T-Net needs an extra orthogonality regulariser for little
  gain on dense correspondence.
- **Normalisation: per-point LayerNorm by default** (``norm="layer"``). BatchNorm pools
  statistics over the points of every cloud in the batch; the channels after the max-pool
  are constant within a cloud, so their statistics come from only 4 × (pairs per step)
  clouds, two of each pair being mirror images: noisy with small batches. It also makes Φ_X
  depend on the other shapes of the batch, differ between training and ``eval()``, and
  needs SyncBatchNorm under DDP. LayerNorm over each point's channels has none of these
  issues. Measured on the toy dataset (2 pairs × 256 points, width 0.5, lr 1e-3), the
  validation error after 40 steps is 5.5 with LayerNorm, 5.9 with BatchNorm and 24 with no
  normalisation (which sits on a plateau for ~100 steps). ``"none"`` and ``"batch"`` stay
  available.
- **The concatenation is never formed.** [local | global] W = local W_l + global W_g, and
  global W_g is computed once per cloud instead of once per point: the same function, ~10x
  fewer multiply-adds in the 1088 -> 512 layer.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

LOCAL = (64, 64)
GLOBAL = (64, 128, 1024)
HEAD = (512, 256, 128)


def max_pool(h: torch.Tensor) -> torch.Tensor:
    """The max over the points of per-point features: h (b, n, c) -> (b, 1, c).

    The values are those of ``h.amax(dim=1, keepdim=True)``. When a gradient is needed (CPU
    tensors), the backward pass routes each channel's gradient to its first arg-max point:
    the arg-max comes from a numba kernel (:mod:`canon._kernels.maxpool`) and the gradient
    is one scatter of b × c values. Torch's own backward of ``amax`` splits the gradient
    over ties with an equality mask, its count and a product over the whole (b, n, c)
    input, and ``max(dim)``'s forward is a slow strided reduction; at the paper's 1024
    channels either was a quarter of the network's time (measured, docs/results.md,
    "Training throughput"). On a tie, the whole gradient goes to the first tied point
    instead of being split: another subgradient of the max. For duplicated points (equal
    features) every weight gets the same gradient either way; ties by rounding, frequent in
    bfloat16, send the channel's gradient down one point's path instead of several.
    """
    if not (h.requires_grad and torch.is_grad_enabled()) or h.is_cuda:
        return h.amax(dim=1, keepdim=True)
    return _MaxPool.apply(h)


def _argmax_points(h: torch.Tensor) -> torch.Tensor:
    """h (b, n, c) CPU tensor -> (b, c) int64, the first index over n of each maximum."""
    from .._kernels import maxpool as K  # numba, only for the max-pool's backward on CPU

    h = h.detach().contiguous()
    arg = np.empty((h.shape[0], h.shape[2]), np.int64)
    if h.dtype in (torch.bfloat16, torch.float16):
        K.argmax_points_bits16(h.view(torch.int16).numpy(), arg)
    elif h.dtype in (torch.float32, torch.float64):
        K.argmax_points_float(h.numpy(), arg)
    else:
        raise TypeError(f"max_pool: unsupported dtype {h.dtype}")
    return torch.from_numpy(arg)


class _MaxPool(torch.autograd.Function):
    """amax over dim 1 whose backward scatters the gradient to the saved arg-max points."""

    @staticmethod
    def forward(ctx, h):
        arg = _argmax_points(h).unsqueeze(1)                   # (b, 1, c)
        ctx.save_for_backward(arg)
        ctx.shape, ctx.dtype = h.shape, h.dtype
        return h.detach().gather(1, arg)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g):
        (arg,) = ctx.saved_tensors
        if ctx.dtype in (torch.bfloat16, torch.float16):
            # the 16-bit scatter is ~10x faster on the bits (int16) than on the floats
            grad = torch.zeros(ctx.shape, dtype=torch.int16)
            grad.scatter_(1, arg, g.contiguous().view(torch.int16))
            return grad.view(ctx.dtype)
        return torch.zeros(ctx.shape, dtype=g.dtype).scatter_(1, arg, g)


def _width(c: int, width: float) -> int:
    return max(1, int(round(c * width)))


class _PointNorm(nn.Module):
    """A normalisation over the channels of (b, n, c) per-point features."""

    def __init__(self, kind: str, c: int):
        super().__init__()
        self.kind = kind
        if kind == "layer":
            self.norm = nn.LayerNorm(c)
        elif kind == "batch":
            self.norm = nn.BatchNorm1d(c)
        elif kind != "none":
            raise ValueError(f"unknown norm {kind!r} (none, layer, batch)")

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        if self.kind == "none":
            return h
        if self.kind == "batch":
            return self.norm(h.reshape(-1, h.shape[-1])).reshape(h.shape)
        return self.norm(h)


class _Block(nn.Module):
    """Linear -> norm -> ReLU on the last axis."""

    def __init__(self, c_in: int, c_out: int, norm: str):
        super().__init__()
        self.linear = nn.Linear(c_in, c_out)
        self.norm = _PointNorm(norm, c_out)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.norm(self.linear(h)))


class PointNetSeg(nn.Module):
    """PointNet segmentation network mapping each point to a k-dimensional embedding.

    Args:
        k: output dimension (the paper: 50).
        width: multiplier on every hidden width (1.0 = the paper's network).
        norm: ``"none"``, ``"layer"`` or ``"batch"``, after every hidden linear layer.

    ``forward(points)``: points (b, n, 3) float32 -> Φ (b, n, k) float32; (n, 3) -> (n, k).
    One module embeds X, X_f, Y and Y_f alike (Siamese weights).
    """

    def __init__(self, k: int = 50, width: float = 1.0, norm: str = "layer"):
        super().__init__()
        self.k, self.width, self.norm_kind = int(k), float(width), norm
        loc = [_width(c, width) for c in LOCAL]
        glo = [_width(c, width) for c in GLOBAL]
        head = [_width(c, width) for c in HEAD]
        self.local = nn.Sequential(*[_Block(a, b, norm) for a, b in zip([3] + loc[:-1], loc)])
        self.glob = nn.Sequential(*[_Block(a, b, norm) for a, b in zip([loc[-1]] + glo[:-1], glo)])
        # The first head layer acts on [local | global]; held as two linears (see module doc).
        self.head_local = nn.Linear(loc[-1], head[0])
        self.head_global = nn.Linear(glo[-1], head[0], bias=False)
        self.head_norm = _PointNorm(norm, head[0])
        self.head = nn.Sequential(*[_Block(a, b, norm) for a, b in zip(head[:-1], head[1:])])
        self.out = nn.Linear(head[-1], self.k)

    def arch(self) -> dict:
        """The constructor arguments (stored in checkpoints)."""
        return {"k": self.k, "width": self.width, "norm": self.norm_kind}

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        squeeze = points.dim() == 2
        if squeeze:
            points = points.unsqueeze(0)
        if points.dim() != 3 or points.shape[-1] != 3:
            raise ValueError(f"points must be (b, n, 3) or (n, 3), got {tuple(points.shape)}")
        local = self.local(points)                              # (b, n, 64w)
        glob = max_pool(self.glob(local))                       # (b, 1, 1024w)
        h = self.head_local(local) + self.head_global(glob)     # == Linear([local | global])
        h = self.head(torch.relu(self.head_norm(h)))
        phi = self.out(h)                                       # (b, n, k)
        return phi.squeeze(0) if squeeze else phi


def _split_weights(w: torch.Tensor, f_in: int, gen: torch.Generator, jitter: float
                   ) -> torch.Tensor:
    """w (out, in) -> (out, in * f_in): each input column tiled f_in times, its copies
    weighted by random shares that sum to 1 (so a tiled input gives the same output)."""
    if f_in == 1:
        return w.clone()
    share = 1.0 + jitter * (2.0 * torch.rand((f_in,) + tuple(w.shape), generator=gen,
                                               dtype=w.dtype) - 1.0)
    share = share / share.sum(dim=0, keepdim=True)             # (f_in, out, in), sums to 1
    return torch.cat([w * share[r] for r in range(f_in)], dim=1)


@torch.no_grad()
def widen(model: PointNetSeg, factor: int, seed: int = 0, jitter: float = 0.5) -> PointNetSeg:
    """A :class:`PointNetSeg` ``factor`` times as wide that computes the same function.

    Every hidden channel is copied ``factor`` times (channel j of the wide layer is channel
    j mod c of the narrow one). A per-point LayerNorm of a tiled vector is the tiled
    LayerNorm (same mean, same variance), the max-pool and ReLU act per channel, and each
    linear layer reads its tiled input with weights split between the copies by random
    shares in [1 − jitter, 1 + jitter] / Σ, which sum to 1: Φ is unchanged up to rounding
    (Net2WiderNet's function-preserving growth, Chen et al. 2016, with LayerNorm). The
    unequal shares give the copies different gradients, so training separates them; equal
    shares (``jitter`` = 0) would keep them identical for ever. ``seed`` fixes the shares.
    Only ``norm`` "layer" or "none" (BatchNorm's batch statistics are not tiled here).
    """
    if int(factor) != factor or factor < 1:
        raise ValueError(f"widen: factor must be a positive integer, got {factor!r}")
    if model.norm_kind not in ("layer", "none"):
        raise ValueError(f"widen: norm {model.norm_kind!r} is not supported (layer, none)")
    factor = int(factor)
    param = next(model.parameters())
    wide = PointNetSeg(k=model.k, width=model.width * factor, norm=model.norm_kind).to(
        device=param.device, dtype=param.dtype)
    gen = torch.Generator().manual_seed(int(seed))
    src, dst = dict(model.named_parameters()), dict(wide.named_parameters())
    for name, w in src.items():
        target = dst[name]
        if w.dim() == 1:                                      # biases, LayerNorm affine
            target.copy_(w.repeat(target.shape[0] // w.shape[0]))
            continue
        f_out, f_in = target.shape[0] // w.shape[0], target.shape[1] // w.shape[1]
        if (f_out * w.shape[0], f_in * w.shape[1]) != tuple(target.shape):
            raise ValueError(f"widen: {name} {tuple(w.shape)} does not tile to "
                             f"{tuple(target.shape)} (a width not divisible by the factor)")
        target.copy_(_split_weights(w, f_in, gen, jitter).repeat(f_out, 1))
    return wide


def build_model(k: int = 50, width: float = 1.0, norm: str = "layer") -> PointNetSeg:
    """A fresh :class:`PointNetSeg` (seed torch beforehand for reproducible weights)."""
    return PointNetSeg(k=k, width=width, norm=norm)

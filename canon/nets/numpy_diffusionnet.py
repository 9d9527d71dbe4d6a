"""The DiffusionNet backbone (:mod:`canon.nets.diffusionnet`) in eval mode, in NumPy float32,
for the torch-free inference path (:mod:`canon.nets.numpy_forward`, ``canon match``).

The same function as the torch module, layer by layer: a linear layer, blocks of spectral
diffusion (Φ (exp(−λ t) ⊙ Φᵀ M u)), gradient features (tanh(Re(conj(w) ⊙ A w)), w = G h,
with scipy sparse G) and a residual MLP, then a linear layer to k.
"""
from __future__ import annotations

import numpy as np

from data_tools.operators import INPUTS, N_DESCRIPTORS, ShapeOperators

ARCH_KEYS = {"backbone", "k", "width", "blocks", "inputs", "k_eig", "dropout"}


class NumpyDiffusionNet:
    """Built from a checkpoint's ``arch`` (``backbone: diffusionnet``) and a weight set
    (``take(name, shape) -> float32 array``, ``finish()``: :class:`canon.nets.numpy_forward.
    _WeightSet`), which checks every weight's shape.

    ``forward(features, ops)``: features (n, c_in) float32 (:func:`data_tools.operators.
    input_features`), ``ops`` the shape's :class:`~data_tools.operators.ShapeOperators` ->
    Φ (n, k) float32.
    """

    def __init__(self, arch: dict, weights, path="<checkpoint>"):
        if set(arch) - ARCH_KEYS or arch.get("inputs") not in INPUTS:
            raise ValueError(f"{path}: unknown architecture {arch!r}")
        self.k, self.width, self.n_blocks = int(arch["k"]), int(arch["width"]), int(arch["blocks"])
        self.inputs, self.k_eig = arch["inputs"], int(arch["k_eig"])
        c, take = self.width, weights.take
        self.first = (take("first.weight", (c, N_DESCRIPTORS[self.inputs])),
                      take("first.bias", (c,)))
        self.blocks = []
        for i in range(self.n_blocks):
            p = f"blocks.{i}"
            self.blocks.append({
                "time": np.maximum(take(f"{p}.time", (c,)), 0.0),
                "a_re": take(f"{p}.a_re.weight", (c, c)), "a_im": take(f"{p}.a_im.weight", (c, c)),
                "mlp0": (take(f"{p}.mlp.0.weight", (c, 3 * c)), take(f"{p}.mlp.0.bias", (c,))),
                "mlp1": (take(f"{p}.mlp.3.weight", (c, c)), take(f"{p}.mlp.3.bias", (c,))),
            })
        self.last = (take("last.weight", (self.k, c)), take("last.bias", (self.k,)))
        weights.finish()

    def forward(self, features: np.ndarray, ops: ShapeOperators) -> np.ndarray:
        """features (n, c_in) float32, ``ops`` of the same shape -> Φ (n, k) float32."""
        evecs = np.ascontiguousarray(ops.evecs[:, :self.k_eig], np.float32)
        evals = np.asarray(ops.evals[:self.k_eig], np.float32)
        mass = np.asarray(ops.mass, np.float32)[:, None]
        gx, gy = ops.grad_x.tocsr(), ops.grad_y.tocsr()
        h = np.asarray(features, np.float32) @ self.first[0].T + self.first[1]
        for b in self.blocks:
            coef = evecs.T @ (mass * h)
            d = evecs @ (np.exp(-evals[:, None] * b["time"][None, :]) * coef)
            wx, wy = np.asarray(gx @ d, np.float32), np.asarray(gy @ d, np.float32)
            bx = wx @ b["a_re"].T - wy @ b["a_im"].T
            by = wy @ b["a_re"].T + wx @ b["a_im"].T
            g = np.tanh(wx * bx + wy * by)
            m = np.maximum(np.concatenate([h, d, g], 1) @ b["mlp0"][0].T + b["mlp0"][1], 0)
            h = h + (m @ b["mlp1"][0].T + b["mlp1"][1])
        return (h @ self.last[0].T + self.last[1]).astype(np.float32)

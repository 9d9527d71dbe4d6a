"""Inference without torch: a canon checkpoint read and its networks run in NumPy alone.

``import torch`` costs 4-6 s of CPU on the 2-core machine this project runs on, most of a
single-pair ``python -m canon match`` (docs/match.md). Nothing of inference needs torch:
the networks are a handful of matrix products, LayerNorms, ReLUs and a max-pool. This module

- reads the checkpoint with :mod:`canon.checkpoint`'s torch-free reader
  (:func:`~canon.checkpoint.read_checkpoint`, no torch needed to unpickle it);
- runs :class:`NumpyPointNet` (the embedding network of :mod:`canon.nets.pointnet`) and
  :class:`NumpyFrameNet` (the canonical-frame network of :mod:`canon.nets.frame`, which a
  checkpoint may carry under ``"frame"``), with the input normalisation the checkpoint's
  config declares (:func:`canon.geometry.normalize_points`, the function
  :mod:`canon.training.data` uses too); :class:`NumpyModel` puts them together as
  :func:`canon.matching.api.embed` does.

The embeddings agree with torch's to float32 rounding (BLAS differences: about 1e-6 of the
embedding's scale; tests/test_numpy_forward.py states the tolerance it asserts), so the
nearest-neighbour map is the same on all but the vertices whose two nearest candidates are
that close. ``canon match`` uses this path for nearest-neighbour matching
(:mod:`canon.cli.match`, ``--backend``); training, evaluation and the public
:func:`canon.load_model` / :func:`canon.embed` stay on torch.

The input normalisation, the turns about the up axis and the view-averaged facing angle
are :mod:`canon.geometry`'s (torch-free), the same functions :mod:`canon.training.data` and
:mod:`canon.nets.frame` use; they are re-exported here (``normalization``, ``turn``, ...).
"""
from __future__ import annotations

import numpy as np

from ..checkpoint import (FRAME_FORMAT, SCHEDULE_KEYS, CheckpointError, read_checkpoint,
                          resolve_model)
from ..models import frame_network
from .intrinsic_frame import FORMAT as INTRINSIC_FORMAT, FrameBank, IntrinsicFrame

# the input normalisation and turns, shared with canon.training.data / canon.nets.frame; re-exported
from ..geometry import (FRAME_POINTS, VOXEL_CELLS, face_forward, mean_facing,  # noqa: F401
                       normalization, normalize_points, turn, voxel_thinning)


#: points per forward pass of :meth:`NumpyPointNet.forward` (as :data:`canon.matching.api.EMBED_CHUNK`)
EMBED_CHUNK = 65536
#: LayerNorm's / BatchNorm's epsilon (torch's default, which canon's networks use)
NORM_EPS = 1e-5


# ----------------------------------------------------------------------------- layers

def _linear(h: np.ndarray, W: np.ndarray, b: np.ndarray | None) -> np.ndarray:
    """h (n, c_in) float32 @ W.T (W: (c_out, c_in)) + b (c_out,) -> (n, c_out) float32."""
    out = h @ W.T
    if b is not None:
        out += b
    return out


class _Norm:
    """A per-point normalisation over the channels of (n, c) features: ``"layer"``
    (LayerNorm: each row's mean and biased variance), ``"batch"`` (BatchNorm in eval mode:
    the running statistics) or ``"none"``; then the affine weight and bias."""

    def __init__(self, kind: str, params: dict | None):
        self.kind = kind
        if kind == "layer":
            self.w, self.b = params["weight"], params["bias"]
        elif kind == "batch":
            scale = params["weight"] / np.sqrt(params["running_var"] + np.float32(NORM_EPS))
            self.scale = scale.astype(np.float32)
            self.shift = (params["bias"] - params["running_mean"] * scale).astype(np.float32)

    def __call__(self, h: np.ndarray) -> np.ndarray:
        """h (n, c) float32 -> (n, c) float32 (h may be overwritten)."""
        if self.kind == "none":
            return h
        if self.kind == "batch":
            h *= self.scale
            h += self.shift
            return h
        mean = h.mean(axis=-1, keepdims=True)
        h -= mean
        var = np.einsum("ij,ij->i", h, h)[:, None] / np.float32(h.shape[-1])
        h *= 1.0 / np.sqrt(var + np.float32(NORM_EPS))
        h *= self.w
        h += self.b
        return h


def _relu(h: np.ndarray) -> np.ndarray:
    return np.maximum(h, 0, out=h)


class _WeightSet:
    """A state dict being consumed: ``take(name, shape)`` returns the float32 array and
    checks its shape; ``finish()`` fails on weights nothing took (as a strict
    ``load_state_dict``)."""

    def __init__(self, state: dict, path, what: str):
        if not isinstance(state, dict):
            raise CheckpointError(f"{path}: {what} weights are not a state dict")
        self.state, self.path, self.what, self.used = state, path, what, set()

    def take(self, name: str, shape: tuple) -> np.ndarray:
        if name not in self.state:
            raise CheckpointError(f"{self.path}: {self.what} weights do not fit the architecture "
                                  f"(missing {name!r}; a checkpoint of a different "
                                  "architecture or canon version)")
        a = self.state[name]
        if not isinstance(a, np.ndarray) or tuple(a.shape) != tuple(shape):
            got = tuple(a.shape) if isinstance(a, np.ndarray) else type(a).__name__
            raise CheckpointError(f"{self.path}: {self.what} weights do not fit the "
                                  f"architecture ({name!r} is {got}, expected {tuple(shape)})")
        self.used.add(name)
        return np.ascontiguousarray(a, dtype=np.float32)

    def norm(self, prefix: str, kind: str, c: int) -> _Norm:
        if kind == "none":
            return _Norm("none", None)
        keys = ("weight", "bias") if kind == "layer" else \
            ("weight", "bias", "running_mean", "running_var")
        params = {k: self.take(f"{prefix}.{k}", (c,)) for k in keys}
        if kind == "batch" and f"{prefix}.num_batches_tracked" in self.state:
            self.used.add(f"{prefix}.num_batches_tracked")
        return _Norm(kind, params)

    def finish(self):
        extra = sorted(set(self.state) - self.used)
        if extra:
            raise CheckpointError(f"{self.path}: {self.what} weights do not fit the architecture "
                                  f"(unexpected {extra[:3]}{' ...' if len(extra) > 3 else ''})")


# ----------------------------------------------------------------------------- networks

#: hidden widths of canon.nets.pointnet.PointNetSeg before the width multiplier (the tests check
#: they are canon.nets.pointnet's)
POINTNET_LOCAL, POINTNET_GLOBAL, POINTNET_HEAD = (64, 64), (64, 128, 1024), (512, 256, 128)
#: FrameNet's per-point and head widths before the multiplier (canon.nets.frame.WIDTHS / HEAD)
FRAME_WIDTHS, FRAME_HEAD = (64, 128, 256), (128, 64)


class NumpyPointNet:
    """:class:`canon.nets.pointnet.PointNetSeg` in eval mode, in NumPy float32.

    Built from a checkpoint's ``arch`` (``k``, ``width``, ``norm``) and ``model`` state dict
    (NumPy arrays, :func:`read_checkpoint`); every weight is checked against the shape the
    architecture gives, and a missing or unexpected one is a :class:`CheckpointError`.

    ``forward(points)``: points (n, 3) float32, already normalised as the model's input ->
    Φ (n, k) float32. Layers as in :mod:`canon.nets.pointnet`: local (n, 64w) -> global MLP ->
    max over the n points (1, 1024w) -> head_local(local) + head_global(global) -> norm ->
    ReLU -> head MLP -> out (linear).
    """

    def __init__(self, arch: dict, state: dict, path="<checkpoint>"):
        try:
            k, width, norm = int(arch["k"]), float(arch.get("width", 1.0)), arch.get("norm", "layer")
        except (TypeError, KeyError, ValueError) as e:
            raise CheckpointError(f"{path}: unknown architecture {arch!r} ({e})") from None
        if norm not in ("none", "layer", "batch") or set(arch) - {"k", "width", "norm"}:
            raise CheckpointError(f"{path}: unknown architecture {arch!r}")
        self.k, self.width, self.norm_kind = k, width, norm
        wd = lambda c: max(1, int(round(c * width)))  # noqa: E731  (canon.nets.pointnet._width)
        loc = [wd(c) for c in POINTNET_LOCAL]
        glo = [wd(c) for c in POINTNET_GLOBAL]
        head = [wd(c) for c in POINTNET_HEAD]
        ws = _WeightSet(state, path, "model")

        def blocks(prefix, dims):
            out = []
            for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
                out.append((ws.take(f"{prefix}.{i}.linear.weight", (b, a)),
                            ws.take(f"{prefix}.{i}.linear.bias", (b,)),
                            ws.norm(f"{prefix}.{i}.norm.norm", norm, b)))
            return out

        self.local = blocks("local", [3] + loc)
        self.glob = blocks("glob", [loc[-1]] + glo)
        self.head_local = (ws.take("head_local.weight", (head[0], loc[-1])),
                           ws.take("head_local.bias", (head[0],)))
        self.head_global = ws.take("head_global.weight", (head[0], glo[-1]))
        self.head_norm = ws.norm("head_norm.norm", norm, head[0])
        self.head = blocks("head", head)
        self.out = (ws.take("out.weight", (k, head[-1])), ws.take("out.bias", (k,)))
        ws.finish()

    @staticmethod
    def _mlp(h, blocks):
        for W, b, nrm in blocks:
            h = _relu(nrm(_linear(h, W, b)))
        return h

    def _local(self, p):
        return self._mlp(np.ascontiguousarray(p, np.float32), self.local)

    def _head(self, local, hg):
        h = _linear(local, *self.head_local)
        h += hg
        h = self._mlp(_relu(self.head_norm(h)), self.head)
        return _linear(h, *self.out)

    def forward(self, points: np.ndarray, chunk: int = EMBED_CHUNK) -> np.ndarray:
        """points (n, 3) float32 (the network's input) -> Φ (n, k) float32. Runs ``chunk``
        points at a time with the exact max-pool (as :func:`canon.matching.api.embed_chunked`):
        memory is that of one chunk (~1.3 KB a point at width 0.5)."""
        p = np.asarray(points, np.float32)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
            raise ValueError(f"points must be (n, 3) with n >= 1, got shape {p.shape}")
        n = p.shape[0]
        if n <= chunk:
            local = self._local(p)
            glob = self._mlp(local, self.glob).max(axis=0, keepdims=True)     # (1, 1024w)
            return self._head(local, glob @ self.head_global.T)
        glob = None
        for s in range(0, n, chunk):
            g = self._mlp(self._local(p[s:s + chunk]), self.glob).max(axis=0, keepdims=True)
            glob = g if glob is None else np.maximum(glob, g)
        hg = glob @ self.head_global.T
        out = np.empty((n, self.k), np.float32)
        for s in range(0, n, chunk):
            out[s:s + chunk] = self._head(self._local(p[s:s + chunk]), hg)
        return out

    __call__ = forward


class NumpyFrameNet:
    """:class:`canon.nets.frame.FrameNet` in NumPy float32: clouds (b, n, 3), normalised
    (``"unit"``) -> facing vectors (b, 2) in the horizontal plane's (a, b) coordinates.
    Per-point Linear -> LayerNorm -> ReLU layers, max over the n points, then the head's
    Linear -> LayerNorm -> ReLU layers and a final Linear to 2. Built from a frame payload
    (``{"format": "canon.frame", "arch": {"up_axis", "width"}, "model": state dict}``)."""

    def __init__(self, payload: dict, source="<frame>"):
        if not isinstance(payload, dict) or payload.get("format") != FRAME_FORMAT:
            raise CheckpointError(f"{source}: not a canon frame checkpoint (no format "
                                  f"{FRAME_FORMAT!r})")
        try:
            arch = payload["arch"]
            self.up_axis, self.width = int(arch.get("up_axis", 1)), float(arch.get("width", 1.0))
            state = payload["model"]
        except (TypeError, KeyError, ValueError, AttributeError) as e:
            raise CheckpointError(f"{source}: frame weights do not load ({e})") from None
        wd = lambda c: max(4, int(round(c * self.width)))  # noqa: E731  (canon.nets.frame.FrameNet)
        w, h = [wd(c) for c in FRAME_WIDTHS], [wd(c) for c in FRAME_HEAD]
        ws = _WeightSet(state, source, "frame")

        def seq(prefix, dims, first=0):
            out, i = [], first
            for a, b in zip(dims[:-1], dims[1:]):
                ln = _Norm("layer", {"weight": ws.take(f"{prefix}.{i + 1}.weight", (b,)),
                                     "bias": ws.take(f"{prefix}.{i + 1}.bias", (b,))})
                out.append((ws.take(f"{prefix}.{i}.weight", (b, a)),
                            ws.take(f"{prefix}.{i}.bias", (b,)), ln))
                i += 3                       # Linear, LayerNorm, ReLU
            return out, i

        self.point, _ = seq("point", [3] + w)
        self.head, last = seq("head", [w[-1]] + h)
        self.out = (ws.take(f"head.{last}.weight", (2, h[-1])), ws.take(f"head.{last}.bias", (2,)))
        ws.finish()

    def forward(self, clouds: np.ndarray) -> np.ndarray:
        """clouds (b, n, 3) float32 -> (b, 2) float32."""
        c = np.asarray(clouds, np.float32)
        b, n, _ = c.shape
        h = NumpyPointNet._mlp(np.ascontiguousarray(c.reshape(b * n, 3)), self.point)
        g = h.reshape(b, n, -1).max(axis=1)
        return _linear(NumpyPointNet._mlp(g, self.head), *self.out)

    __call__ = forward


# ----------------------------------------------------------------------------- inputs

def facing_angle(frame: NumpyFrameNet, points: np.ndarray, views: int = 8, seed: int = 0) -> float:
    """:func:`canon.nets.frame.facing_angle` with a :class:`NumpyFrameNet`: the angle (radians,
    in (-π, π]) the shape faces, averaged over ``views`` turned copies of (at most
    :data:`FRAME_POINTS` seeded random) points (n, 3) (:func:`canon.geometry.mean_facing`)."""
    return mean_facing(frame, points, frame.up_axis, views, seed)


def canonicalize(frame: NumpyFrameNet, points: np.ndarray, views: int = 8) -> np.ndarray:
    """:func:`canon.nets.frame.canonicalize`: points (n, 3) turned about the up axis through
    their mean so that the shape faces the frame's +b axis (:func:`canon.geometry.face_forward`).
    (n, 3) float32."""
    return face_forward(frame, points, frame.up_axis, views)


# ----------------------------------------------------------------------------- model

class NumpyModel:
    """A canon checkpoint's embedding, torch-free: ``embed(points)`` is
    :func:`canon.matching.api.embed` (canonical frame when the checkpoint carries one, the config's
    input normalisation, the PointNet) up to float32 rounding.

    Attributes: ``config`` (:class:`~canon.config.Config`), ``net``
    (:class:`NumpyPointNet`), ``frame`` (:class:`NumpyFrameNet` or None), ``k``, ``path``.
    """

    def __init__(self, ckpt: dict, path="<checkpoint>"):
        self.path = path
        self.config = ckpt["config_obj"]
        arch = ckpt["arch"]
        self.backbone = arch.get("backbone", "pointnet") if isinstance(arch, dict) else "pointnet"
        if self.backbone == "diffusionnet":
            # here, not at the top: the DiffusionNet path needs scipy (its operators), the
            # PointNet path of `canon match` stays NumPy-only
            from .numpy_diffusionnet import NumpyDiffusionNet

            ws = _WeightSet(ckpt["model"], path, "model")
            try:
                self.net = NumpyDiffusionNet(arch, ws, path)
            except (TypeError, KeyError, ValueError) as e:
                raise CheckpointError(f"{path}: unknown architecture {arch!r} ({e})") from None
        else:
            self.net = NumpyPointNet(arch, ckpt["model"], path)
        self.k = self.net.k
        self.frame = None
        if ckpt.get("frame") is not None:
            self.frame = NumpyFrameNet(ckpt["frame"], f"{path} (frame)")
        #: a DiffusionNet model's reference bodies (canon.nets.intrinsic_frame), or None
        self.frame_bank = ckpt.get("frame_bank")
        #: the model's own ZoomOut sizes (k0, k1, step) for two full shapes and for a part,
        #: or None (canon.matching.refine.model_schedules)
        for key in SCHEDULE_KEYS.values():
            setattr(self, key, ckpt.get(key))
        self.intrinsic_frame = None
        if ckpt.get("intrinsic_frame") is not None:
            self.intrinsic_frame = load_intrinsic_frame(ckpt["intrinsic_frame"], str(path))

    def model_points(self, points: np.ndarray, scale: float | None = None,
                     faces=None) -> np.ndarray:
        """:func:`canon.matching.api.model_points`: what the network is fed (``scale``: the RMS radius
        to divide by instead of the points' own; ``faces`` for the intrinsic frame's
        operators). (n, 3) -> (n, 3) float32."""
        if self.intrinsic_frame is not None:
            points = self.intrinsic_frame(points, faces)
        if self.frame is not None:
            points = canonicalize(self.frame, points)
        return normalize_points(points, self.config.normalize,
                                getattr(self.config, "unit_radius", 1.0), scale)

    @property
    def is_diffusionnet(self) -> bool:
        return self.backbone == "diffusionnet"

    def embed(self, points, chunk: int = EMBED_CHUNK, scale: float | None = None,
              faces=None) -> np.ndarray:
        """Φ (n, k) float32 of points (n, 3) (any float dtype; cast to float32 first, as
        :func:`canon.matching.api.embed` does), computed ``chunk`` points at a time; ``scale`` as in
        :func:`canon.matching.api.embed`. The DiffusionNet backbone runs on the shape's operators
        (from ``faces`` (m, 3), or as a point cloud without them), all n points at once."""
        p = np.asarray(points)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
            raise ValueError(f"points must be (n, 3) with n >= 1, got shape {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("points contains non-finite coordinates")
        p = p.astype(np.float32)
        if self.is_diffusionnet:
            from data_tools.operators import cached_operators, input_features  # scipy

            ops = cached_operators(p, faces, self.net.k_eig)
            return self.net.forward(input_features(self.net.inputs, ops,
                                                   self.model_points(p, scale, faces)), ops)
        return self.net.forward(self.model_points(p, scale, faces), chunk)


def load_intrinsic_frame(record, source: str = "<checkpoint>") -> IntrinsicFrame:
    """The :class:`~canon.nets.intrinsic_frame.IntrinsicFrame` a checkpoint's
    ``"intrinsic_frame"`` record names (a DiffusionNet model by shipped name or path, whose
    checkpoint carries the bank; for a name, its frozen copy :func:`canon.models.frame_network`
    where there is one). Raises :class:`CheckpointError` naming ``source`` for a damaged
    record, a model that is not an intrinsic DiffusionNet or has no bank."""
    if not isinstance(record, dict) or record.get("format") != INTRINSIC_FORMAT \
            or "model" not in record:
        raise CheckpointError(f"{source}: not an intrinsic frame record "
                              f"(format {INTRINSIC_FORMAT!r})")
    backbone = load_model(frame_network(str(record["model"])) or record["model"])
    try:
        return IntrinsicFrame(backbone, FrameBank.from_payload(backbone.frame_bank,
                                                               str(backbone.path)), source)
    except ValueError as e:
        raise CheckpointError(f"{source} (intrinsic frame): {e}") from None


def load_model(path) -> NumpyModel:
    """A :class:`NumpyModel` from a checkpoint file, or a shipped model's name (as
    :func:`canon.matching.api.load_model`, without torch). Raises :class:`CheckpointError` naming the
    file (missing, damaged, not canon's, weights of another architecture) or
    :class:`~canon.checkpoint.TorchNeeded` (valid, but needs torch to read)."""
    path = resolve_model(path)
    return NumpyModel(read_checkpoint(path), path)

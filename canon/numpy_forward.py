"""Inference without torch: a canon checkpoint read and its networks run in NumPy alone.

``import torch`` costs 4-6 s of CPU on the 2-core machine this project runs on, most of a
single-pair ``python -m canon match`` (docs/match.md). Nothing of inference needs torch:
the networks are a handful of matrix products, LayerNorms, ReLUs and a max-pool. This module

- reads a checkpoint written by ``torch.save`` (:func:`read_checkpoint`) without torch: the
  file is a zip archive holding a pickle (``<prefix>/data.pkl``) whose tensors are rebuilt
  by ``torch._utils._rebuild_tensor_v2`` from storages named by persistent ids
  ``("storage", <torch.FloatStorage etc.>, key, location, numel)``, the storage bytes being
  the archive member ``<prefix>/data/<key>`` in the byte order of ``<prefix>/byteorder``
  (little-endian when absent). :class:`_CheckpointUnpickler` maps exactly those globals
  (plus ``collections.OrderedDict``) to NumPy builders and refuses every other global, as
  ``torch.load(weights_only=True)`` does; a file it cannot read that way (an old non-zip
  torch file, a tensor subclass, ...) raises :class:`TorchNeeded`, a file that is damaged
  raises :class:`CheckpointError` naming it;
- runs :class:`NumpyPointNet` (the embedding network of :mod:`canon.model`) and
  :class:`NumpyFrameNet` (the canonical-frame network of :mod:`canon.frame`, which a
  checkpoint may carry under ``"frame"``), with the input normalisation the checkpoint's
  config declares (:func:`canon.geometry.normalize_points`, the function
  :mod:`canon.data` uses too); :class:`NumpyModel` puts them together as
  :func:`canon.api.embed` does.

The embeddings agree with torch's to float32 rounding (BLAS differences: about 1e-6 of the
embedding's scale; tests/test_numpy_forward.py states the tolerance it asserts), so the
nearest-neighbour map is the same on all but the vertices whose two nearest candidates are
that close. ``canon match`` uses this path for nearest-neighbour matching
(:mod:`canon.match_cli`, ``--backend``); training, evaluation and the public
:func:`canon.load_model` / :func:`canon.embed` stay on torch.

The input normalisation, the turns about the up axis and the view-averaged facing angle
are :mod:`canon.geometry`'s (torch-free), the same functions :mod:`canon.data` and
:mod:`canon.frame` use; they are re-exported here (``normalization``, ``turn``, ...).
"""
from __future__ import annotations

import collections
import pickle
import zipfile
from pathlib import Path

import numpy as np

# the input normalisation and turns, shared with canon.data / canon.frame; re-exported
from .geometry import (FRAME_POINTS, VOXEL_CELLS, face_forward, mean_facing,  # noqa: F401
                       normalization, normalize_points, turn, voxel_thinning)

CHECKPOINT_FORMAT = "canon.checkpoint"
CHECKPOINT_VERSION = 1
FRAME_FORMAT = "canon.frame"

#: points per forward pass of :meth:`NumpyPointNet.forward` (as :data:`canon.api.EMBED_CHUNK`)
EMBED_CHUNK = 65536
#: LayerNorm's / BatchNorm's epsilon (torch's default, which canon's networks use)
NORM_EPS = 1e-5


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated, not canon's, or of a different architecture.

    Defined here (torch-free) and re-exported as :class:`canon.api.CheckpointError`: the
    same class on both paths."""


class TorchNeeded(CheckpointError):
    """A checkpoint that is not damaged but holds something this torch-free reader does not
    rebuild (a legacy non-zip torch file, an unknown global in its pickle): load it with
    torch (:func:`canon.api.load_model`). The message says what and names the file."""


# ----------------------------------------------------------------------------- reading .pt

#: torch storage type name -> NumPy dtype of its elements (bfloat16: raw uint16, converted)
_STORAGE_DTYPES = {
    "FloatStorage": np.float32, "DoubleStorage": np.float64, "HalfStorage": np.float16,
    "BFloat16Storage": "bfloat16", "LongStorage": np.int64, "IntStorage": np.int32,
    "ShortStorage": np.int16, "CharStorage": np.int8, "ByteStorage": np.uint8,
    "BoolStorage": np.bool_, "UntypedStorage": np.uint8,
}


class _StorageType:
    """Stands for ``torch.<Name>Storage`` in the pickle: carries the element dtype."""

    def __init__(self, name: str):
        self.name = name
        self.dtype = _STORAGE_DTYPES[name]


class _Damaged(Exception):
    """Raised inside the unpickler for inconsistent storages; turned into CheckpointError."""


class _Unknown(Exception):
    """Raised inside the unpickler for a global it does not rebuild; -> TorchNeeded."""


def _rebuild_tensor(storage, storage_offset, size, stride, requires_grad=False,
                    backward_hooks=None, metadata=None):
    """``torch._utils._rebuild_tensor_v2``: a strided view of a storage -> a NumPy array of
    shape ``size`` (a copy, C-contiguous). Raises _Damaged if it reaches past the storage."""
    size = tuple(int(s) for s in size)
    stride = tuple(int(s) for s in stride)
    if len(size) != len(stride) or any(s < 0 for s in size) or any(s < 0 for s in stride):
        raise _Damaged(f"tensor of size {size} with strides {stride}")
    if 0 in size:
        return np.zeros(size, storage.dtype)
    last = int(storage_offset) + sum((n - 1) * s for n, s in zip(size, stride))
    if storage_offset < 0 or last >= storage.size:
        raise _Damaged(f"tensor of size {size} reaches element {last} of a storage of "
                       f"{storage.size}")
    view = np.lib.stride_tricks.as_strided(storage[int(storage_offset):], shape=size,
                                           strides=[s * storage.itemsize for s in stride])
    return np.array(view)


def _rebuild_parameter(data, requires_grad=False, backward_hooks=None):
    """``torch._utils._rebuild_parameter``: the parameter's data."""
    return data


class _CheckpointUnpickler(pickle.Unpickler):
    """Unpickles a torch zip checkpoint's ``data.pkl`` into dicts / lists / NumPy arrays.

    ``find_class`` resolves only torch's tensor rebuild functions, its storage types and
    ``collections.OrderedDict`` (no other code can be reached from the file);
    ``persistent_load`` reads storage ``key`` from ``<prefix>/data/<key>`` of the archive as
    a 1-D array of ``numel`` elements (``numel`` checked against the member's size)."""

    _GLOBALS = {
        ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor,
        ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
        ("collections", "OrderedDict"): collections.OrderedDict,
    }

    def __init__(self, file, archive: zipfile.ZipFile, prefix: str, byteorder: str):
        super().__init__(file)
        self.archive, self.prefix, self.byteorder = archive, prefix, byteorder
        self.storages: dict[str, np.ndarray] = {}

    def find_class(self, module, name):
        if (module, name) in self._GLOBALS:
            return self._GLOBALS[(module, name)]
        if module == "torch" and name in _STORAGE_DTYPES:
            return _StorageType(name)
        raise _Unknown(f"{module}.{name}")

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"
                and isinstance(pid[1], _StorageType)):
            raise _Unknown(f"persistent id {pid!r:.80}")
        _, stype, key, _location, numel = pid
        key = str(key)
        if key not in self.storages:
            member = f"{self.prefix}data/{key}"
            try:
                raw = self.archive.read(member)
            except KeyError:
                raise _Damaged(f"storage {member} is missing from the archive") from None
            dtype = stype.dtype
            if dtype == "bfloat16":          # the upper half of a float32
                u16 = np.frombuffer(raw, np.dtype(np.uint16).newbyteorder(self.byteorder))
                arr = (u16.astype(np.uint32) << 16).view(np.float32)
            else:
                dt = np.dtype(dtype)
                if dt.itemsize > 1:
                    dt = dt.newbyteorder(self.byteorder)
                if len(raw) % dt.itemsize:
                    raise _Damaged(f"storage {member}: {len(raw)} bytes is not a whole number "
                                   f"of {dt.itemsize}-byte elements")
                arr = np.frombuffer(raw, dt).astype(dt.newbyteorder("="), copy=False)
            if stype.name != "UntypedStorage" and arr.size != int(numel):
                raise _Damaged(f"storage {member}: {arr.size} elements, the pickle says "
                               f"{numel}")
            self.storages[key] = arr
        return self.storages[key]


def load_pt(path) -> object:
    """The object a ``torch.save`` zip file holds, with NumPy arrays for its tensors.

    Raises :class:`CheckpointError` (naming the file) for a missing, truncated or corrupt
    file (bad zip, CRC error, broken pickle, storages of the wrong size) and
    :class:`TorchNeeded` for a valid file this reader does not handle (a legacy non-zip
    torch file, globals other than torch's tensor rebuilders)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    with open(path, "rb") as f:
        head = f.read(4)
    if head[:2] != b"PK":
        if head[:1] == b"\x80":
            raise TorchNeeded(f"{path}: a legacy (non-zip) torch file; the torch-free reader "
                              "reads only torch's zip format")
        raise CheckpointError(f"{path}: unreadable, corrupt or truncated checkpoint (not a "
                              "zip archive: neither torch's format nor a checkpoint)")
    try:
        with zipfile.ZipFile(path) as archive:
            pkl = [n for n in archive.namelist() if n == "data.pkl" or n.endswith("/data.pkl")]
            if len(pkl) != 1:
                raise _Damaged(f"{len(pkl)} data.pkl records in the archive (torch writes one)")
            prefix = pkl[0][: -len("data.pkl")]
            byteorder = "<"
            if f"{prefix}byteorder" in archive.namelist():
                order = archive.read(f"{prefix}byteorder").decode("ascii", "replace").strip()
                if order not in ("little", "big"):
                    raise _Damaged(f"byteorder record {order!r}")
                byteorder = "<" if order == "little" else ">"
            with archive.open(pkl[0]) as f:
                return _CheckpointUnpickler(f, archive, prefix, byteorder).load()
    except _Unknown as e:
        raise TorchNeeded(f"{path}: holds {e}, which the torch-free reader does not rebuild "
                          "(load it with torch)") from None
    except _Damaged as e:
        raise CheckpointError(f"{path}: unreadable, corrupt or truncated checkpoint ({e})") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, pickle.UnpicklingError, EOFError,
            ValueError, TypeError, KeyError, IndexError, AttributeError, OSError) as e:
        raise CheckpointError(f"{path}: unreadable, corrupt or truncated checkpoint "
                              f"({type(e).__name__}: {e})") from None


def check_checkpoint(ckpt, path) -> dict:
    """The checks every reader of a canon checkpoint makes once the file is loaded (format
    tag, version, required keys, a valid stored config); adds ``config_obj`` and returns
    ``ckpt``. Raises :class:`CheckpointError` naming ``path``. Used by this module's
    :func:`read_checkpoint` and by :func:`canon.api.read_checkpoint` (torch)."""
    from .config import ConfigError, config_from_dict

    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a canon checkpoint (no format tag "
                              f"{CHECKPOINT_FORMAT!r}; a bare state_dict or another project's file?)")
    if ckpt.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: checkpoint version {ckpt.get('version')}, this canon "
                              f"reads {CHECKPOINT_VERSION}")
    for key in ("config", "arch", "model"):
        if key not in ckpt:
            raise CheckpointError(f"{path}: canon checkpoint without {key!r}: truncated or corrupt")
    try:
        ckpt["config_obj"] = config_from_dict(ckpt["config"], source=f"{path} (stored config)")
    except ConfigError as e:
        raise CheckpointError(f"{path}: stored config is not valid for this canon: {e}") from e
    return ckpt


def read_checkpoint(path) -> dict:
    """:func:`canon.api.read_checkpoint` without torch: the checked checkpoint dict, tensors
    as NumPy arrays, ``config_obj`` the stored :class:`~canon.config.Config`. The same
    checks and messages (:func:`check_checkpoint`)."""
    path = Path(path)
    return check_checkpoint(load_pt(path), path)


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

#: hidden widths of canon.model.PointNetSeg before the width multiplier (the tests check
#: they are canon.model's)
POINTNET_LOCAL, POINTNET_GLOBAL, POINTNET_HEAD = (64, 64), (64, 128, 1024), (512, 256, 128)
#: FrameNet's per-point and head widths before the multiplier (canon.frame.WIDTHS / HEAD)
FRAME_WIDTHS, FRAME_HEAD = (64, 128, 256), (128, 64)


class NumpyPointNet:
    """:class:`canon.model.PointNetSeg` in eval mode, in NumPy float32.

    Built from a checkpoint's ``arch`` (``k``, ``width``, ``norm``) and ``model`` state dict
    (NumPy arrays, :func:`read_checkpoint`); every weight is checked against the shape the
    architecture gives, and a missing or unexpected one is a :class:`CheckpointError`.

    ``forward(points)``: points (n, 3) float32, already normalised as the model's input ->
    Φ (n, k) float32. Layers as in :mod:`canon.model`: local (n, 64w) -> global MLP ->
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
        wd = lambda c: max(1, int(round(c * width)))  # noqa: E731  (canon.model._width)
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
        points at a time with the exact max-pool (as :func:`canon.api.embed_chunked`):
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
    """:class:`canon.frame.FrameNet` in NumPy float32: clouds (b, n, 3), normalised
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
        wd = lambda c: max(4, int(round(c * self.width)))  # noqa: E731  (canon.frame.FrameNet)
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
    """:func:`canon.frame.facing_angle` with a :class:`NumpyFrameNet`: the angle (radians,
    in (-π, π]) the shape faces, averaged over ``views`` turned copies of (at most
    :data:`FRAME_POINTS` seeded random) points (n, 3) (:func:`canon.geometry.mean_facing`)."""
    return mean_facing(frame, points, frame.up_axis, views, seed)


def canonicalize(frame: NumpyFrameNet, points: np.ndarray, views: int = 8) -> np.ndarray:
    """:func:`canon.frame.canonicalize`: points (n, 3) turned about the up axis through
    their mean so that the shape faces the frame's +b axis (:func:`canon.geometry.face_forward`).
    (n, 3) float32."""
    return face_forward(frame, points, frame.up_axis, views)


# ----------------------------------------------------------------------------- model

class NumpyModel:
    """A canon checkpoint's embedding, torch-free: ``embed(points)`` is
    :func:`canon.api.embed` (canonical frame when the checkpoint carries one, the config's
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
            from .nets.numpy_diffusionnet import NumpyDiffusionNet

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

    def model_points(self, points: np.ndarray, scale: float | None = None) -> np.ndarray:
        """:func:`canon.api.model_points`: what the network is fed (``scale``: the RMS radius
        to divide by instead of the points' own). (n, 3) -> (n, 3) float32."""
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
        :func:`canon.api.embed` does), computed ``chunk`` points at a time; ``scale`` as in
        :func:`canon.api.embed`. The DiffusionNet backbone runs on the shape's operators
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
                                                   self.model_points(p, scale)), ops)
        return self.net.forward(self.model_points(p, scale), chunk)


def resolve_model(name_or_path):
    """:func:`canon.api.resolve_model` without torch: a checkpoint path as given, or the file
    of a shipped model for a bare name (``"faust_r"``) that is not an existing file; an
    unknown bare name raises :class:`CheckpointError`."""
    if not isinstance(name_or_path, str):
        return name_or_path
    p = Path(name_or_path)
    if p.exists() or p.suffix or len(p.parts) != 1 or not name_or_path:
        return name_or_path
    from .models import UnknownModel, model_path

    try:
        return model_path(name_or_path)
    except UnknownModel as e:
        raise CheckpointError(f"{name_or_path}: no such checkpoint file, and {e}") from None


def load_model(path) -> NumpyModel:
    """A :class:`NumpyModel` from a checkpoint file, or a shipped model's name (as
    :func:`canon.api.load_model`, without torch). Raises :class:`CheckpointError` naming the
    file (missing, damaged, not canon's, weights of another architecture) or
    :class:`TorchNeeded` (valid, but needs torch to read)."""
    path = resolve_model(path)
    return NumpyModel(read_checkpoint(path), path)

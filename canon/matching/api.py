"""Public API: load a trained model, embed shapes, match them.

>>> model = load_model("runs/paper_full/best.pt")
>>> phi_x = embed(model, points_x)              # (n_x, k) float32
>>> map_xy = match(points_x, points_y, model)   # (n_x,) int64: x_i -> y_{map_xy[i]}
>>> map_xy = match(V_x, V_y, model, refine="zoomout", faces_x=F_x, faces_y=F_y)
>>> map_xy = match(V_part, V_whole, model, refine="partial", faces_x=F_part, faces_y=F_whole)

Checkpoints are plain ``torch.save`` dicts that load with ``weights_only=True``; their format,
checks and the shipped-model lookup are :mod:`canon.checkpoint`'s (torch-free).
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch

from data_tools.cache import atomic_write_bytes
from data_tools.operators import cached_operators

from ..config import Config
from ..geometry import rms_radius
from ..nets.pointnet import PointNetSeg, max_pool
from ..nets.diffusionnet import DiffusionNet, TorchOperators, input_features
from ..nets.frame import frame_from_payload
from ..nets.marin import MarinNet
from ..nets.inputs import as_points as _as_points, config_of as _config_of, model_points
from ..nets.numpy_forward import load_intrinsic_frame
from .neighbors import CSLS_K, SEARCHES, search as search_map
from .refine import (REFINES, basis_size, model_schedules, refine as refine_map, refine_method,
                     spectral_basis)
# CheckpointError and resolve_model are the torch-free canon.checkpoint's: both inference paths
# raise the same class and resolve names the same way (re-exported: canon.CheckpointError)
from ..checkpoint import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, CheckpointError,  # noqa: F401
                         SCHEDULE_KEYS, check_checkpoint, resolve_model)


# ----------------------------------------------------------------------------- checkpoint I/O

def save_checkpoint(path, payload: dict) -> None:
    """Write a checkpoint dict atomically (temporary file in the same folder + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **payload}, buf)
    atomic_write_bytes(path, buf.getvalue())


def read_checkpoint(path, device="cpu") -> dict:
    """Load and check a checkpoint dict (``weights_only=True``); raises :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # truncated zip, foreign pickle, garbage bytes
        raise CheckpointError(f"{path}: unreadable, corrupt or truncated checkpoint "
                              f"({type(e).__name__}: {e})") from e
    return check_checkpoint(ckpt, path)


def model_from_checkpoint(ckpt: dict, path="<checkpoint>", device="cpu") -> PointNetSeg:
    """Rebuild the network a checkpoint dict describes and load its weights: a
    :class:`PointNetSeg`, or a :class:`canon.nets.marin.MarinNet` where ``arch["method"]`` is
    ``"marin"`` (the baseline of Marin et al. 2020)."""
    arch = ckpt["arch"]
    try:
        if isinstance(arch, dict) and arch.get("method") == "marin":
            model = MarinNet(**{k: v for k, v in arch.items() if k != "method"},
                             stage=ckpt["config_obj"].marin_stage)
        elif isinstance(arch, dict) and arch.get("backbone") == "diffusionnet":
            model = DiffusionNet(**{k: v for k, v in arch.items() if k != "backbone"})
        else:
            model = PointNetSeg(**arch)
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: unknown architecture {arch!r} ({e})") from e
    try:
        model.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()
        raise CheckpointError(
            f"{path}: weights do not fit the architecture {arch!r} recorded in the checkpoint "
            f"(a checkpoint of a different architecture or canon version): "
            f"{' '.join(first[:3])}") from e
    model.config = ckpt["config_obj"]
    model.data_frame = dict(ckpt.get("data_frame") or {})  # the training data's frame record
    model.frame = None
    if ckpt.get("frame") is not None:
        try:
            model.frame = frame_from_payload(ckpt["frame"], f"{path} (frame)").to(device)
        except ValueError as e:
            raise CheckpointError(str(e)) from e
    model.frame_bank = ckpt.get("frame_bank")     # a DiffusionNet's reference bodies, or None
    for key in SCHEDULE_KEYS.values():           # its own ZoomOut sizes per method, or None
        setattr(model, key, ckpt.get(key))
    model.intrinsic_frame = None                 # the 3D frame (canon.nets.intrinsic_frame)
    if ckpt.get("intrinsic_frame") is not None:
        model.intrinsic_frame = load_intrinsic_frame(ckpt["intrinsic_frame"], str(path))
    return model.to(device).eval()


# ----------------------------------------------------------------------------- public API

def load_model(path, device="cpu") -> PointNetSeg:
    """A trained model from a checkpoint, in ``eval()`` mode on ``device``.

    ``path``: a checkpoint file, or the name of a shipped model (``"faust_r"``,
    ``"faust_r_euc"``, ``"synthetic"``; ``python -m canon models`` lists them).

    The model carries its training :class:`~canon.config.Config` as ``model.config`` (the
    input normalisation :func:`embed` applies comes from there). Raises
    :class:`CheckpointError`, naming the file, for a missing, corrupt or truncated file, a
    file that is not a canon checkpoint, or weights of a different architecture.
    """
    path = resolve_model(path)
    return model_from_checkpoint(read_checkpoint(path, device), path, device)


def is_diffusionnet(model) -> bool:
    """Whether ``model`` (or the module a DDP wrapper holds) is the DiffusionNet backbone."""
    return isinstance(getattr(model, "module", model), DiffusionNet)


def _as_faces(faces, n: int):
    if faces is None:
        return None
    faces = np.asarray(faces.detach().cpu().numpy() if isinstance(faces, torch.Tensor)
                       else faces)
    if faces.size == 0:
        return None
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= n:
        raise ValueError(f"faces must be (m, 3) vertex indices in [0, {n}), got shape "
                         f"{faces.shape}")
    return faces.astype(np.int64)


@torch.no_grad()
def embed(model, points, scale: float | None = None, faces=None) -> np.ndarray:
    """Φ = f_θ(points): (n, 3) numpy or torch -> (n, k) np.float32, at full resolution.

    Applies the model's input normalisation (``model.config.normalize``) exactly as in
    training. ``scale`` (``normalize: unit``; in the points' units) is the RMS radius to
    divide by instead of the points' own: for a model with ``scale_from: target``, the
    full shape's (:func:`target_scale`; :func:`embed_pair` does this). Runs in ``eval()``
    mode without gradients, on the model's device; the model's train/eval mode is restored
    afterwards.

    ``faces`` (m, 3): the DiffusionNet backbone computes the shape's operators from the
    mesh (:func:`data_tools.operators.cached_operators`; without faces, as a point cloud);
    the PointNet ignores them.
    """
    if getattr(model, "pairwise", False):
        raise TypeError("this model's maps need both shapes (the Marin baseline): use "
                        "canon.baselines.marin.match(points_x, points_y, model)")
    raw = _as_points(points, "points")
    faces = _as_faces(faces, len(raw))
    p = model_points(model, raw, scale, faces)
    param = next(model.parameters())
    was_training = model.training
    model.eval()
    try:
        if is_diffusionnet(model):
            phi = _embed_diffusionnet(model, raw, p, faces, param)
        else:
            phi = model(torch.from_numpy(p).to(param.device, param.dtype)[None])[0]
    finally:
        model.train(was_training)
    return phi.float().cpu().numpy()


def _embed_diffusionnet(model, raw: np.ndarray, p: np.ndarray, faces, param) -> torch.Tensor:
    """DiffusionNet's Φ (n, k) of one shape: operators of the raw points (intrinsic, so in
    any frame and units), input features from them or, for ``inputs: xyz``, the normalised
    points ``p``."""
    net = getattr(model, "module", model)
    ops = cached_operators(raw, faces, net.k_eig)
    feat = input_features(net.inputs, ops, p)
    t_ops = TorchOperators.from_numpy(ops, net.k_eig).to(param.device)
    return net(torch.from_numpy(feat).to(param.device, param.dtype), t_ops)


def target_scale(model, points_y) -> float | None:
    """The ``scale`` to embed a shape X with when it is matched to ``points_y`` (n_y, 3):
    Y's RMS radius (:func:`canon.training.data.rms_radius`) for a model with ``scale_from: target``
    (X a part of Y, in Y's units), None (X's own) otherwise."""
    if getattr(_config_of(model), "scale_from", "self") != "target":
        return None
    return rms_radius(_as_points(points_y, "points_y"))


def embed_pair(model, points_x, points_y, faces_x=None, faces_y=None
               ) -> tuple[np.ndarray, np.ndarray]:
    """(Φ_X (n_x, k), Φ_Y (n_y, k)) for matching X -> Y: :func:`embed` of each, X with
    :func:`target_scale` (Y's RMS radius where the model says ``scale_from: target``);
    faces for the DiffusionNet backbone's operators."""
    return (embed(model, points_x, target_scale(model, points_y), faces_x),
            embed(model, points_y, None, faces_y))


def shape_matcher(model, search: str = "nn", k: int = CSLS_K):
    """map_fn(x, y) -> map_xy (n_x,) int64 for named shapes (objects with ``.name`` and
    ``.points``, e.g. :class:`data_tools.shape.Shape`): the ``search``
    (:func:`canon.matching.neighbors.search`: ``"nn"`` nearest neighbours, ``"csls"`` hub-corrected
    with ``k``) on :func:`embed_pair`, each shape embedded once per scale it is needed at and
    each target's :func:`target_scale` computed once (caches keyed by name)."""
    phis: dict[tuple, np.ndarray] = {}
    scales: dict[str, float | None] = {}

    def phi(shape, scale):
        if (shape.name, scale) not in phis:
            phis[shape.name, scale] = embed(model, shape.points, scale,
                                            getattr(shape, "faces", None))
        return phis[shape.name, scale]

    def map_fn(x, y) -> np.ndarray:
        if y.name not in scales:
            scales[y.name] = target_scale(model, y.points)
        return search_map(phi(x, scales[y.name]), phi(y, None), search, k)

    return map_fn


def match(points_x, points_y, model, *, refine: str = "none", faces_x=None, faces_y=None,
          schedule=None, search: str = "nn") -> np.ndarray:
    """Pointwise map X -> Y by a search in embedding space (nearest neighbours by default),
    at full resolution.

    points_x (n_x, 3), points_y (n_y, 3) (numpy or torch). Returns ``map_xy`` (n_x,) int64:
    ``map_xy[i] = argmin_j ‖Φ_X[i] − Φ_Y[j]‖``, i.e. x_i -> y_{map_xy[i]}, with Φ_X, Φ_Y from
    :func:`embed_pair` (X at Y's scale for a ``scale_from: target`` model).
    ``search="csls"`` reads the map with hubs penalised instead
    (:func:`canon.matching.neighbors.csls_neighbors`, k = :data:`canon.matching.neighbors.CSLS_K`; full shapes;
    docs/matching.md).

    ``refine`` then refines the map in the shapes' Laplace-Beltrami bases (a mesh's
    cotangent one with ``faces_x`` (m_x, 3) / ``faces_y`` (m_y, 3), a point cloud's where they
    are None; :mod:`canon.matching.refine`): ``"zoomout"``, two full shapes
    (:func:`~canon.matching.refine.zoomout`); ``"partial"``, X a part of the whole Y, in
    any units (:func:`~canon.matching.refine.partial_zoomout`); ``"auto"``, partial where
    the source mesh has an open boundary the target lacks
    (:func:`~canon.matching.refine.is_part`), else zoomout. ``schedule`` (k0, k1, step)
    defaults to the method's (:func:`~canon.matching.refine.default_schedule`): the model's
    own where it records one (:func:`~canon.matching.refine.model_schedules`).
    """
    if search not in SEARCHES:
        raise ValueError(f"search must be one of {', '.join(SEARCHES)}, got {search!r}")
    if refine not in REFINES:
        raise ValueError(f"refine must be one of {', '.join(REFINES)}, got {refine!r}")
    map_xy = search_map(*embed_pair(model, points_x, points_y, faces_x, faces_y), search)
    if refine == "none":
        return map_xy
    px, py = _as_points(points_x, "points_x"), _as_points(points_y, "points_y")
    method = refine_method(refine, px, faces_x, py, faces_y)
    own = model_schedules(model)
    k = basis_size(method, schedule, own)
    return refine_map(map_xy, spectral_basis(px, faces_x, k), spectral_basis(py, faces_y, k),
                      method, schedule, points=(px, py), own=own)


#: points per forward pass in :func:`embed_chunked`
EMBED_CHUNK = 65536


@torch.no_grad()
def embed_chunked(model, points, chunk: int = EMBED_CHUNK,
                  scale: float | None = None, faces=None) -> np.ndarray:
    """:func:`embed` in bounded memory: the same Φ (n, k), computed ``chunk`` points at a time.

    The PointNet's max-pool sees the whole cloud, which stays exact in chunks: pass 1 runs
    the shared per-point layers chunk by chunk and keeps the running maximum of the global
    branch; pass 2 runs the head chunk by chunk with that global feature. Peak memory is
    that of one ``chunk``-point forward pass (~1.3 KB a point at width 0.5) instead of n
    points'. For n <= chunk it is :func:`embed`. Only for :class:`~canon.nets.pointnet.PointNetSeg`.
    ``faces`` (m, 3): the mesh, for the model's intrinsic frame (if it has one).
    """
    p = _as_points(points, "points")
    if p.shape[0] <= chunk:
        return embed(model, p, scale, faces)
    net = getattr(model, "module", model)
    p = model_points(model, p, scale, _as_faces(faces, len(p)))
    param = next(net.parameters())
    was_training = net.training
    net.eval()
    try:
        glob = None
        for s in range(0, p.shape[0], chunk):
            x = torch.from_numpy(p[s:s + chunk]).to(param.device, param.dtype)[None]
            g = max_pool(net.glob(net.local(x)))
            glob = g if glob is None else torch.maximum(glob, g)
        hg = net.head_global(glob)
        out = np.empty((p.shape[0], net.k), np.float32)
        for s in range(0, p.shape[0], chunk):
            x = torch.from_numpy(p[s:s + chunk]).to(param.device, param.dtype)[None]
            h = net.head_local(net.local(x)) + hg
            h = net.head(torch.relu(net.head_norm(h)))
            out[s:s + chunk] = net.out(h)[0].float().cpu().numpy()
    finally:
        net.train(was_training)
    return out

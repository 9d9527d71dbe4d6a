"""The canonical-frame network: a small PointNet that predicts the direction a shape faces in
the horizontal plane, and the inference that turns a shape to face +z with it.

- :class:`FrameNet`: per-point MLP, max-pool, MLP; maps a cloud (b, n, 3), normalised like
  the embedding's input (``"unit"``), to a vector (b, 2) in the horizontal plane's (a, b)
  coordinates (:func:`canon.geometry.plane_axes`): the direction the body faces.
- :func:`facing_angle`: the predicted facing angle of a cloud, averaged over ``views``
  copies turned by known angles (each copy's prediction turned back and the unit vectors
  averaged).
- :func:`canonicalize`: points turned about the up axis through their centroid by minus
  that angle: the shape then faces +z. :func:`canon.matching.api.embed` calls it when a model
  carries a frame network (``model.frame``, stored in the checkpoint under ``"frame"``).
- :func:`save_frame`, :func:`frame_from_payload`, :func:`load_frame`: a frame network's file
  (format tag :data:`canon.checkpoint.FRAME_FORMAT`).

Its training and the ``python -m canon.frame`` tools are :mod:`canon.training.frame`'s.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch
from torch import nn

from data_tools.cache import atomic_write_bytes

from ..checkpoint import FRAME_FORMAT
from ..geometry import (FRAME_POINTS, face_forward, mean_facing,  # noqa: F401  (re-exported)
                        normalize_points, turn)
from ..geometry import plane_axes as _plane_axes
from .pointnet import max_pool

WIDTHS = (64, 128, 256)
HEAD = (128, 64)


class FrameNet(nn.Module):
    """Cloud (b, n, 3), normalised -> facing vector (b, 2) in (a, b) plane coordinates
    (see :func:`_plane_axes`); its direction is the prediction, its length is free."""

    def __init__(self, up_axis: int = 1, width: float = 1.0):
        super().__init__()
        self.up_axis, self.width = int(up_axis), float(width)
        w = [max(4, int(round(c * width))) for c in WIDTHS]
        h = [max(4, int(round(c * width))) for c in HEAD]
        layers, c_in = [], 3
        for c in w:
            layers += [nn.Linear(c_in, c), nn.LayerNorm(c), nn.ReLU()]
            c_in = c
        self.point = nn.Sequential(*layers)
        head, c_in = [], w[-1]
        for c in h:
            head += [nn.Linear(c_in, c), nn.LayerNorm(c), nn.ReLU()]
            c_in = c
        head.append(nn.Linear(c_in, 2))
        self.head = nn.Sequential(*head)

    def arch(self) -> dict:
        return {"up_axis": self.up_axis, "width": self.width}

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.head(max_pool(self.point(points))[:, 0])


def _predictor(frame: FrameNet):
    """``frame`` as :func:`canon.geometry.mean_facing`'s ``predict``: clouds (b, n, 3)
    float32 -> (b, 2) float64, run in eval mode without gradients on the frame's device and
    dtype (its training mode is restored afterwards)."""
    param = next(frame.parameters())

    def predict(batch: np.ndarray) -> np.ndarray:
        was = frame.training
        frame.eval()
        try:
            with torch.no_grad():
                x = torch.from_numpy(batch).to(param.device, param.dtype)
                return frame(x).double().cpu().numpy()
        finally:
            frame.train(was)
    return predict


def facing_angle(frame: FrameNet, points: np.ndarray, views: int = 8, seed: int = 0) -> float:
    """The angle θ (radians, in (-π, π]) the shape faces, predicted by ``frame``.

    points (n, 3) in any units. ``views`` copies turned by 2πj/views are predicted, each
    prediction turned back by its copy's angle, and the unit vectors averaged
    (:func:`canon.geometry.mean_facing`, on at most :data:`FRAME_POINTS` seeded points).
    """
    return mean_facing(_predictor(frame), points, frame.up_axis, views, seed)


def canonicalize(frame: FrameNet, points: np.ndarray, views: int = 8) -> np.ndarray:
    """Points (n, 3) turned about the up axis through their mean so that the shape faces
    the frame's +b axis (+z for y up). (n, 3) float32; the order of the points is kept
    (:func:`canon.geometry.face_forward`)."""
    return face_forward(_predictor(frame), points, frame.up_axis, views)


def save_frame(path, frame: FrameNet, opt=None, step: int = 0, meta: dict | None = None):
    """Write a frame checkpoint atomically (weights, and the optimizer when given)."""
    buf = io.BytesIO()
    torch.save({"format": FRAME_FORMAT, "arch": frame.arch(), "model": frame.state_dict(),
                "optimizer": None if opt is None else opt.state_dict(), "step": step,
                "rng": torch.get_rng_state(), "meta": meta or {}}, buf)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(Path(path), buf.getvalue())


def frame_from_payload(payload: dict, source: str = "<frame>") -> FrameNet:
    """A :class:`FrameNet` from a frame checkpoint dict (or a model checkpoint's "frame")."""
    if not isinstance(payload, dict) or payload.get("format") != FRAME_FORMAT:
        raise ValueError(f"{source}: not a canon frame checkpoint (no format {FRAME_FORMAT!r})")
    try:
        frame = FrameNet(**payload["arch"])
        frame.load_state_dict(payload["model"])
    except (TypeError, KeyError, RuntimeError) as e:
        raise ValueError(f"{source}: frame weights do not load ({e})") from e
    return frame.eval()


def load_frame(path) -> FrameNet:
    """A :class:`FrameNet` from a file written by :func:`save_frame`, or the frame network
    a model checkpoint carries (:func:`attach`)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such frame checkpoint")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise ValueError(f"{path}: unreadable frame checkpoint ({type(e).__name__}: {e})") from e
    if isinstance(payload, dict) and isinstance(payload.get("frame"), dict):
        payload = payload["frame"]
    return frame_from_payload(payload, str(path))

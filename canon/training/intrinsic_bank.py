"""The intrinsic frame's tools (:mod:`canon.nets.intrinsic_frame`): build a DiffusionNet
model's bank of reference bodies, record the frame in another model's checkpoint, and measure
its rotation errors on a prepared dataset.

Command line (``python -m canon.frame``)::

    python -m canon.frame bank --model DN.pt --data DIR --refs tr_reg_000,...,tr_reg_009 --out DN2.pt
    python -m canon.frame attach --model CKPT --intrinsic faust_r_dn --out CKPT2
    python -m canon.frame rotations --model CKPT --data DIR [--split test] [--cloud] [--out E.json]
"""
from __future__ import annotations

import json
import math

import numpy as np

from data_tools.cache import PreparedDataset, atomic_write_bytes

from ..config import INTRINSIC_DN_INPUTS
from ..geometry import plane_axes, random_rotation
from ..models import KEEP_KEYS
from ..matching.api import read_checkpoint, save_checkpoint
from ..nets.intrinsic_frame import FrameBank, build_bank, frame_record
from ..nets.numpy_forward import NumpyModel, load_intrinsic_frame, load_model


def _ordered(ckpt: dict) -> dict:
    """A checkpoint dict with the training-only keys read_checkpoint adds removed and the
    shipped keys first, in :data:`canon.models.KEEP_KEYS` order (so a shipped model written
    here is byte for byte what ``canon models --build`` writes from it)."""
    ckpt = {k: v for k, v in ckpt.items() if k not in ("config_obj", "format", "version")}
    return {**{k: ckpt[k] for k in KEEP_KEYS if k in ckpt},
            **{k: v for k, v in ckpt.items() if k not in KEEP_KEYS}}


def _save(path, ckpt: dict) -> None:
    """Write ``ckpt`` (:func:`_ordered`), then read it back and write it again as ``canon
    models --build`` does, so that a shipped model written here is byte for byte what a
    build from it writes (pickle shares repeated strings by object identity, in which a
    fresh dict and a read one differ)."""
    save_checkpoint(path, _ordered(ckpt))
    save_checkpoint(path, _ordered(read_checkpoint(path)))


def _tensors(payload: dict) -> dict:
    """The bank's arrays as torch tensors, for ``torch.save``."""
    import torch  # the writer of checkpoints

    return {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v
            for k, v in payload.items()}


def write_bank(model_path, data, refs: list[str], out_path, points: int = 1000,
               seed: int = 0) -> FrameBank:
    """Write a copy of the DiffusionNet checkpoint ``model_path`` carrying a bank (under
    ``"frame_bank"``) of the shapes ``refs`` of the prepared dataset ``data``, in the
    dataset's frame (``points`` seeded vertices of each, their embedding by that model)."""
    model = load_model(model_path)
    if not getattr(model, "is_diffusionnet", False) \
            or model.net.inputs not in INTRINSIC_DN_INPUTS:
        raise ValueError(f"{model_path}: a bank needs a DiffusionNet model on intrinsic input")
    ds = PreparedDataset(data)
    up = "xyz".index((ds.manifest.get("frame") or {}).get("up", "y"))
    shapes = [(name, (s := ds.shape(name)).points, s.faces) for name in refs]
    bank = build_bank(lambda P, F: model.embed(P, faces=F), shapes, points, seed, up)
    ckpt = read_checkpoint(model_path)
    ckpt["frame_bank"] = _tensors(bank.payload())
    _save(out_path, ckpt)
    return bank


def attach_intrinsic(model_path, backbone: str, out_path) -> None:
    """Write a copy of model checkpoint ``model_path`` whose inputs are first turned by the
    intrinsic frame of the DiffusionNet model ``backbone`` (a shipped name or a path; its
    bank must exist: checked here by loading it)."""
    record = frame_record(backbone)
    load_intrinsic_frame(record, str(model_path))
    ckpt = read_checkpoint(model_path)
    ckpt["intrinsic_frame"] = record
    _save(out_path, ckpt)


def rotation_error(E: np.ndarray, up_axis: int = 1) -> tuple[float, float, float]:
    """(total, up, heading) angles in degrees of the residual rotation E (3, 3) (the identity
    for a perfect frame): the whole rotation's angle, the angle between E·up and up, and the
    turn of E·forward about the up axis (forward: the axis after up, cyclically)."""
    total = math.degrees(math.acos(np.clip((np.trace(E) - 1) / 2, -1, 1)))
    a_ax, b_ax = plane_axes(up_axis)
    f = E @ np.eye(3)[b_ax]
    up_err = math.degrees(math.acos(np.clip(float(E[up_axis, up_axis]), -1, 1)))
    heading = abs(math.degrees(math.atan2(f[a_ax], f[b_ax])))
    return total, up_err, heading


def rotation_errors(model: NumpyModel, ds: PreparedDataset, split: str = "test",
                    cloud: bool = False, seed: int = 0) -> dict:
    """{name: (total, up, heading) degrees} of the model's intrinsic frame on each shape of
    ``split`` under its own seeded random rotation (:func:`rotation_error` of R_est R0, the
    shapes' own frame taken as the truth); ``cloud``: the shapes' vertices without faces."""
    frame = model.intrinsic_frame
    if frame is None:
        raise ValueError(f"{model.path}: no intrinsic frame (python -m canon.frame attach "
                         "--intrinsic)")
    rng = np.random.default_rng([seed, 35])
    out = {}
    for name in ds.names(split):
        s = ds.shape(name)
        R0 = random_rotation(rng, "so3").astype(np.float64)
        est = frame.fit(s.points.astype(np.float64) @ R0.T, None if cloud else s.faces)
        out[name] = rotation_error(est.rotation @ R0, frame.bank.up_axis)
    return out


def _summary(rows) -> dict:
    """Median / mean / max of each angle of ``rows`` (m, 3), and how many are over 30
    degrees in all."""
    a = np.asarray(rows, np.float64).reshape(-1, 3)
    out = {f"{k}_{stat}": round(float(f(a[:, i])), 2)
           for i, k in enumerate(("total", "up", "heading"))
           for stat, f in (("median", np.median), ("mean", np.mean), ("max", np.max))}
    out["shapes"] = len(a)
    out["over_30deg"] = int((a[:, 0] > 30).sum())
    return out


def write_rotation_report(errs: dict, path, groups: dict | None = None) -> dict:
    """Summary (:func:`_summary`), one per group of ``groups`` ({name: group}, e.g. the
    pose family) when given, and per-shape rows, written as JSON to ``path`` (atomically);
    returns the summary."""
    summary = _summary(list(errs.values()))
    if groups:
        summary["by_group"] = {g: _summary([errs[n] for n in errs if groups.get(n) == g])
                               for g in sorted(set(groups.values()))}
    if path is not None:
        rows = {n: [round(x, 2) for x in v] for n, v in errs.items()}
        atomic_write_bytes(path, json.dumps({"summary": summary, "shapes": rows},
                                            indent=1).encode())
    return summary


def shape_groups(ds: PreparedDataset, split: str) -> dict:
    """{name: pose family} of a split's shapes whose meta names one (the synthetic
    humans), else {}."""
    out = {}
    for name in ds.names(split):
        family = (ds.shape(name).meta or {}).get("family")
        if family:
            out[name] = str(family)
    return out

"""Training pairs: symmetric-closed subsamples, augmentation and exact targets.

Everything here is numpy on the host; :meth:`PairSampler.batch` returns torch tensors ready
for :func:`canon.losses.terms.pair_losses`. Prepared data are read only through
:class:`data_tools.cache.PreparedDataset`.

Frames. A shape's points are first normalised exactly as :func:`canon.matching.api.embed` does at
test time (:func:`normalize_points`, on the full-resolution points; with ``scale_from:
target``, X by its target Y's RMS radius), then, with ``stretch_aug``,
stretched along each of its own axes (body proportions), rotated and, with
``scale_aug``, scaled (augmentation), then subsampled (uniformly over the vertices or, with
``sampling: area``, over the surface). X_f is the mirror of the network's input cloud
through its centroid (:func:`canon.losses.terms.flip`); full-resolution coordinates go through the
same transforms, so targets P_Y[map_xy_gt[i]] and P_Xf[sym_x[i]] are exact even where the
true image is not in the subsample.

Randomness. The generator of a step is ``np.random.default_rng([seed, rank, step])``: the
sampler has no state beyond (seed, rank, step), so a resumed run draws exactly the batches
the uninterrupted run would have, and every rank of a DDP run draws its own pairs.
"""
from __future__ import annotations

import numpy as np
import torch

from data_tools.cache import PreparedDataset
from data_tools.operators import OperatorCache
from data_tools.shape import Shape, ground_truth_map

from ..config import INTRINSIC_DN_INPUTS
from ..nets.diffusionnet import TorchOperators, input_features

# the input normalisation, rotations and vertex areas are torch-free (canon match uses them
# without torch): canon.geometry's, re-exported under the names the training code has used
from ..geometry import (VOXEL_CELLS, model_input, normalization, normalize_points,  # noqa: F401
                       random_rotation, rms_radius, vertex_areas, voxel_thinning)


def _weighted_order(rng: np.random.Generator, weights: np.ndarray | None, n: int) -> np.ndarray:
    """A random order of range(n): uniform, or (weights > 0) a draw without replacement with
    probabilities proportional to ``weights`` (sorting by exponential keys E_i / w_i)."""
    if weights is None:
        return rng.permutation(n)
    keys = rng.exponential(size=n) / np.maximum(weights, 1e-300)
    return np.argsort(keys, kind="stable")


def symmetric_subsample(sym: np.ndarray | None, m: int, rng: np.random.Generator,
                        n: int | None = None, weights: np.ndarray | None = None) -> np.ndarray:
    """m point indices closed under the symmetry: (m,) int64.

    sym: (n,) int64 involution, −1 where the counterpart is missing (or None: no symmetry).
    Orbits {i, sym[i]} (pairs, fixed points, and unpaired points) are drawn in random order
    and their points taken until m are reached: "draw half, add their counterparts". Only
    the last orbit can be cut, so at most one point lacks its counterpart. When m exceeds n
    the orbits are drawn again (points repeat). weights: (n,) > 0 or None; when given, the
    orbits are drawn without replacement with probability proportional to the weight of
    their representative (e.g. vertex areas: uniform over the surface).
    """
    if sym is None:
        if n is None:
            raise ValueError("n is needed when sym is None")
        reps = np.arange(n)
        partner = np.full(n, -1, np.int64)
    else:
        sym = np.asarray(sym, np.int64)
        n = sym.shape[0]
        ar = np.arange(n)
        # one representative per orbit: the smaller index of a pair, or a lone point
        reps = ar[(sym < 0) | (sym >= ar)]
        partner = np.where(sym[reps] != reps, sym[reps], -1)
    w = None if weights is None else np.asarray(weights, np.float64)[reps]
    out, have = [], 0
    while have < m:
        order = _weighted_order(rng, w, reps.shape[0])
        a, p = reps[order], partner[order]
        flat = np.stack([a, p], axis=1).reshape(-1)
        flat = flat[flat >= 0]
        out.append(flat[: m - have])
        have += out[-1].shape[0]
    return np.concatenate(out).astype(np.int64)


def restrict_sym(idx: np.ndarray, sym: np.ndarray | None) -> np.ndarray:
    """The symmetry within a subsample: (m,) int64, ``sym_sub[a] = b`` where
    ``idx[b] == sym[idx[a]]``, −1 where the counterpart is not in the subsample."""
    m = idx.shape[0]
    if sym is None:
        return np.full(m, -1, np.int64)
    n = sym.shape[0]
    pos = np.full(n, -1, np.int64)
    pos[idx] = np.arange(m)
    s = sym[idx]
    return np.where(s >= 0, pos[np.maximum(s, 0)], -1).astype(np.int64)


class OperatorStore:
    """The diffusionnet backbone's per-shape operators and intrinsic input features for the
    shapes of a prepared dataset, computed once (stored in the dataset's
    ``operators/k{K}/`` cache, :class:`data_tools.operators.OperatorCache`, so a rerun or a
    killed fill reuses them shape by shape) and kept in memory as torch tensors."""

    def __init__(self, dataset: PreparedDataset, cfg):
        self.ds, self.cfg = dataset, cfg
        self.cache = OperatorCache(dataset.root, cfg.dn_k_eig)
        self._ops: dict[tuple[str, bool], TorchOperators] = {}
        self._feat: dict[tuple[str, bool], torch.Tensor] = {}

    def fill(self, names, progress: bool = True) -> None:
        """Compute or load the operators of ``names`` (a progress bar on stderr): their
        meshes', and their point clouds' too when ``dn_cloud_aug`` > 0."""
        from tqdm import tqdm

        views = (False, True) if self.cfg.dn_cloud_aug > 0 else (False,)
        todo = [(n, c) for n in names for c in views if (n, c) not in self._ops]
        for name, cloud in tqdm(todo, desc="operators", unit="shape",
                                disable=not progress or not todo):
            self.get(self.ds.shape(name), cloud)

    def get(self, s: Shape, cloud: bool = False) -> tuple[TorchOperators, torch.Tensor | None]:
        """(operators, intrinsic input features (n, c) or None for ``dn_inputs: xyz``) of
        shape ``s``: its mesh's, or with ``cloud`` its vertices' as a point cloud (no faces;
        cached as ``NAME.cloud``)."""
        key = (s.name, cloud)
        if key not in self._ops:
            ops = (self.cache.get(f"{s.name}.cloud", s.points, None) if cloud
                   else self.cache.get(s.name, s.points, s.faces))
            self._ops[key] = TorchOperators.from_numpy(ops, self.cfg.dn_k_eig)
            if self.cfg.dn_inputs in INTRINSIC_DN_INPUTS:
                self._feat[key] = torch.from_numpy(input_features(self.cfg.dn_inputs, ops))
        return self._ops[key], self._feat.get(key)


#: batch entries of the diffusionnet backbone that are per-shape lists (vertex counts differ)
LIST_KEYS = ("feat_x", "feat_xf", "feat_y", "feat_yf", "ops_x", "ops_y")


class PairSampler:
    """Draws batches of training pairs (X, Y) from one split of a prepared dataset.

    Pairs are ordered, x != y, and within a class when the manifest's pairing is
    ``"class"``. With pairing ``"target"`` (SHREC'16: partial shapes and one full shape per
    class) a pair is drawn uniformly from ``dataset.pairs(cfg.split)``: a shape of the split
    with its class's target shape (partial -> null), the direction the contest scores and
    the only one with a ground truth. With pairing ``"parts"`` (``prepare parts --split
    train,val``) likewise: a part of the split with a whole shape of its source split (not
    its own), or, with probability ``cfg.whole_pairs``, two distinct wholes of that split.
    Each rank draws ``cfg.batch_size // world`` pairs per step.
    """

    def __init__(self, dataset: PreparedDataset, cfg, rank: int = 0, world: int = 1):
        if cfg.batch_size % world:
            raise ValueError(f"batch_size {cfg.batch_size} is not divisible by {world} ranks")
        self.ds, self.cfg, self.rank, self.world = dataset, cfg, rank, world
        self.per_rank = cfg.batch_size // world
        self.names = dataset.names(cfg.split)
        if not self.names:
            raise ValueError(f"{dataset.root}: split {cfg.split!r} is empty")
        n_keep = getattr(cfg, "train_shapes", 0)
        if n_keep:
            if n_keep > len(self.names):
                raise ValueError(f"{dataset.root}: train_shapes {n_keep} > the "
                                 f"{len(self.names)} shapes of split {cfg.split!r}")
            self.names = self.names[:n_keep]
        sym_method = (dataset.manifest.get("symmetry") or {}).get("method")
        if cfg.uses_symmetry and sym_method == "none":
            raise ValueError(f"{dataset.root}: no symmetry maps (symmetry method 'none'); "
                             "train the 'euc' ablation or prepare with symmetry")
        pairing = dataset.manifest.get("pairing", "all")
        self._target_pairs: list[tuple[str, str]] | None = None
        self._whole_pairs = self._source_whole_pairs(dataset, cfg, pairing)
        if pairing in ("target", "parts"):
            kept = set(self.names)
            self._target_pairs = [p for p in dataset.pairs(cfg.split) if p[0] in kept]
            if not self._target_pairs:
                raise ValueError(f"{dataset.root}: split {cfg.split!r} has no pairs "
                                 f"(pairing {pairing!r}: no shape with a target)")
        by_class = pairing == "class"
        groups: dict[str, list[int]] = {}
        for i, name in enumerate(self.names):
            groups.setdefault(dataset.shape_class(name) if by_class else "", []).append(i)
        self._group_of = [groups[dataset.shape_class(nm) if by_class else ""] for nm in self.names]
        self._areas: dict[str, np.ndarray | None] = {}
        self._scale_from_target = getattr(cfg, "scale_from", "self") == "target"
        if self._scale_from_target and pairing not in ("target", "parts"):
            raise ValueError(f"{dataset.root}: scale_from 'target' needs pairing 'target' "
                             f"or 'parts' (partial -> full shape), the dataset's is {pairing!r}")
        self._radii: dict[str, float] = {}
        self.operators = (OperatorStore(dataset, cfg)
                          if getattr(cfg, "backbone", "pointnet") == "diffusionnet" else None)

    @staticmethod
    def _source_whole_pairs(dataset, cfg, pairing: str) -> list[tuple[str, str]]:
        """With ``cfg.whole_pairs`` > 0 (pairing ``"parts"`` only): the ordered pairs of
        distinct whole shapes whose source split is ``cfg.split``; else []."""
        if cfg.whole_pairs <= 0:
            return []
        if pairing != "parts":
            raise ValueError(f"{dataset.root}: whole_pairs {cfg.whole_pairs} needs pairing "
                             f"'parts' (prepare parts), the dataset's is {pairing!r}")
        origin = dataset.manifest["params"].get("whole_origin") or {}
        pairs = [p for p in dataset.pairs("whole") if origin.get(p[0]) == cfg.split]
        if not pairs:
            raise ValueError(f"{dataset.root}: whole_pairs {cfg.whole_pairs}: no two whole "
                             f"shapes came from split {cfg.split!r}")
        return pairs

    def _weights(self, s: Shape) -> np.ndarray | None:
        """Sampling weights of a shape's points: None (uniform) or its vertex areas."""
        if self.cfg.sampling != "area":
            return None
        if s.name not in self._areas:
            self._areas[s.name] = vertex_areas(s.points, s.faces)
        return self._areas[s.name]

    def draw_pairs(self, rng: np.random.Generator) -> list[tuple[str, str]]:
        """``per_rank`` random ordered pairs (x, y), y != x unless x is alone in its class;
        with pairing ``"target"`` or ``"parts"``, ``per_rank`` draws (with replacement)
        from the split's pairs (and the wholes' pairs, :meth:`_source_whole_pairs`)."""
        if self._target_pairs is not None:
            idx = rng.integers(len(self._target_pairs), size=self.per_rank)
            pairs = [self._target_pairs[int(i)] for i in idx]
            if self._whole_pairs:            # drawn only when on: older runs keep their batches
                whole = rng.random(self.per_rank) < self.cfg.whole_pairs
                pick = rng.integers(len(self._whole_pairs), size=self.per_rank)
                pairs = [self._whole_pairs[int(j)] if w else p
                         for p, w, j in zip(pairs, whole, pick)]
            return pairs
        pairs = []
        for _ in range(self.per_rank):
            i = int(rng.integers(len(self.names)))
            group = self._group_of[i]
            if len(group) == 1:
                j = i
            else:
                j = group[int(rng.integers(len(group) - 1))]
                if j == i:
                    j = group[-1]
            pairs.append((self.names[i], self.names[j]))
        return pairs

    def _radius(self, s: Shape) -> float:
        """:func:`rms_radius` of a shape, computed once."""
        if s.name not in self._radii:
            self._radii[s.name] = rms_radius(s.points)
        return self._radii[s.name]

    def _shape_input(self, s: Shape, rng: np.random.Generator, need_sym: bool,
                     scale: float | None = None):
        cfg = self.cfg
        if need_sym and s.sym is None:
            raise ValueError(f"{self.ds.root}: shape {s.name!r} has no symmetry map")
        full = model_input(s.points, cfg, scale)
        if cfg.stretch_aug > 0:         # drawn only when on: older runs keep their batches
            full = full * np.exp(rng.uniform(-cfg.stretch_aug, cfg.stretch_aug, 3)).astype(
                np.float32)
        full = full @ random_rotation(
            rng, cfg.rotation, cfg.up_axis, getattr(cfg, "rotation_deg", 180.0)).T
        if cfg.scale_aug > 0:
            full = full * np.float32(np.exp(rng.uniform(-cfg.scale_aug, cfg.scale_aug)))
        idx = symmetric_subsample(s.sym, cfg.n_points, rng, n=s.n, weights=self._weights(s))
        return full.astype(np.float32), idx

    def pair(self, x: Shape, y: Shape, rng: np.random.Generator) -> dict:
        """One pair's arrays (numpy, unbatched); see :meth:`batch` for the keys."""
        need_sym = self.cfg.uses_symmetry
        scale_x = self._radius(y) if self._scale_from_target else None
        qx, idx_x = self._shape_input(x, rng, need_sym, scale_x)
        qy, idx_y = self._shape_input(y, rng, need_sym)
        map_xy = ground_truth_map(x, y)[idx_x]
        pos_y = qy[idx_y]
        out = {
            "p_x": qx[idx_x], "p_y": pos_y,
            "euc_target": qy[np.maximum(map_xy, 0)], "euc_mask": map_xy >= 0,
        }
        if need_sym:
            axis = self.cfg.flip_axis
            for key, s, q, idx in (("x", x, qx, idx_x), ("y", y, qy, idx_y)):
                sub = q[idx]
                c = sub.mean(axis=0, keepdims=True)
                qf = q - c
                qf[:, axis] *= -1                   # == canon.losses.terms.flip, full resolution
                sym_full = s.sym[idx]
                out[f"p_{key}f"] = qf[idx]
                out[f"sym_{key}"] = restrict_sym(idx, s.sym)
                out[f"lin_target_{key}"] = qf[np.maximum(sym_full, 0)]
                out[f"lin_mask_{key}"] = sym_full >= 0
                if self.operators is not None:
                    out[f"feat_{key}f"] = torch.from_numpy(qf)
        if self.operators is not None:
            self._diffusionnet_inputs(out, (("x", x, qx, idx_x), ("y", y, qy, idx_y)), rng)
        return out

    def _diffusionnet_inputs(self, out: dict, shapes, rng: np.random.Generator) -> None:
        """Add the diffusionnet backbone's full-resolution entries to a pair's ``out``:
        ``idx_s`` (n,) the subsample's vertex indices, ``ops_s`` the shape's
        :class:`TorchOperators` (its point cloud's with probability ``dn_cloud_aug``, drawn
        only when that is on, so older runs keep their batches), ``feat_s`` (and ``feat_sf``)
        the network input of S (and of its mirror S_f): the intrinsic features (the same for
        both: only the operators differ, by the conjugate gradient) or the full-resolution
        network coordinates."""
        p_cloud = self.cfg.dn_cloud_aug
        for key, s, q, idx in shapes:
            cloud = bool(p_cloud > 0 and rng.random() < p_cloud)
            ops, feat = self.operators.get(s, cloud)
            out[f"idx_{key}"] = idx.astype(np.int64)
            out[f"ops_{key}"] = ops
            if feat is not None:
                out[f"feat_{key}"] = feat
                if f"feat_{key}f" in out:
                    out[f"feat_{key}f"] = feat
            else:
                out[f"feat_{key}"] = torch.from_numpy(q)

    def batch(self, step: int) -> dict:
        """This rank's batch of step ``step``: a dict of torch tensors, b = per-rank pairs.

        ``p_x``, ``p_y`` (b, n, 3) network inputs; ``euc_target`` (b, n, 3) =
        P_Y[map_xy_gt[i]], ``euc_mask`` (b, n) bool; with symmetry losses, for s in x, y:
        ``p_sf`` (b, n, 3) X_f's input, ``sym_s`` (b, n) int64 symmetry within the
        subsample (−1 = none), ``lin_target_s`` (b, n, 3) = P_Xf[sym_x[i]],
        ``lin_mask_s`` (b, n) bool. Also ``names``: the list of (x, y). The diffusionnet
        backbone adds ``idx_s`` (b, n) int64 and the per-shape lists :data:`LIST_KEYS`
        (:meth:`_diffusionnet_inputs`).
        """
        rng = np.random.default_rng([self.cfg.seed, self.rank, int(step)])
        names = self.draw_pairs(rng)
        items = [self.pair(self.ds.shape(a), self.ds.shape(b), rng) for a, b in names]
        out = {k: ([it[k] for it in items] if k in LIST_KEYS
                   else torch.from_numpy(np.stack([it[k] for it in items])))
               for k in items[0]}
        out["names"] = names
        return out

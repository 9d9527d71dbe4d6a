"""An intrinsic canonical frame: the 3D rotation that brings a shape, given in any orientation,
into the frame a model was trained in, found from DiffusionNet correspondences.

A DiffusionNet on intrinsic input (:mod:`canon.nets.diffusionnet`, ``dn_inputs: wks``) embeds
a shape the same whatever its rotation, translation or scale. Its embedding therefore yields
correspondences to a few *reference bodies* stored in the model's frame (a **bank**: for each
reference, points (m, 3) in that frame and their embedding (m, k)), and a rigid fit of the
shape onto the reference it resembles most gives the rotation:

1. Φ = f(X) for the shape X (n, 3) (its mesh operators, or its point cloud's); a seeded
   subsample of at most :data:`QUERY_POINTS` of its points;
2. for each reference r, every sample's nearest reference point in embedding space, then a
   robust similarity fit (iteratively reweighted Kabsch, weights 1 / (1 + (e / median e)²),
   :func:`robust_rotation`) of the samples onto those points: a rotation R_r (det +1, never a
   mirror), a scale and the median residual e_r, in units of the reference's RMS radius;
3. the reference of least residual wins (the one in the nearest pose: a body turned by its
   pose, e.g. FAUST's turned poses, is brought to that pose's own orientation, as the
   training data had it), and X is turned by its R about X's centroid.

Map direction: the correspondences go from X's samples to the reference (X -> bank). The
rotation is returned as ``R`` (3, 3) acting on row vectors as ``(x - c) @ R.T + c``.

Where it is used: a model checkpoint records ``"intrinsic_frame": {"format":
"canon.intrinsic_frame", "model": NAME}`` (a shipped DiffusionNet model's name or a path);
the DiffusionNet checkpoint carries the bank under ``"frame_bank"``. A name is read from its
frozen copy ``canon/models/frames/NAME.pt`` where there is one
(:func:`canon.models.frame_network`): the frame does not move when the shipped model is
retrained. Both inference paths (:mod:`canon.matching.api`, :mod:`canon.nets.numpy_forward`) load it as an
:class:`IntrinsicFrame` and turn every input with it before the heading frame (if any) and
the input normalisation (:func:`canon.nets.inputs.model_points`). NumPy and SciPy only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import INTRINSIC_DN_INPUTS
from ..geometry import PART_BOUNDARY, boundary_ratio

#: the format tag of a model's ``"intrinsic_frame"`` record and of a DiffusionNet checkpoint's
#: ``"frame_bank"``
FORMAT = "canon.intrinsic_frame"
BANK_FORMAT = "canon.frame_bank"
#: samples of the input shape fitted to each reference
QUERY_POINTS = 2000
#: reweighting rounds of :func:`robust_rotation`
IRLS_STEPS = 10
#: above this median residual (in reference RMS radii) the shape is unlike every reference
#: and its frame is not to be trusted (FAUST_r test shapes: 0.06-0.18)
UNSURE_RESIDUAL = 0.3


@dataclass
class FrameBank:
    """Reference bodies in a model's frame: ``points`` (r, m, 3) float32, ``embedding``
    (r, m, k) float32 (the DiffusionNet's Φ at those points), ``names`` (r,) their shape
    names, ``up_axis`` of that frame."""

    names: list
    points: np.ndarray
    embedding: np.ndarray
    up_axis: int = 1

    def __post_init__(self):
        P, E = np.asarray(self.points), np.asarray(self.embedding)
        if P.ndim != 3 or P.shape[2] != 3 or E.ndim != 3 or E.shape[:2] != P.shape[:2]:
            raise ValueError(f"a frame bank needs points (r, m, 3) and embedding (r, m, k) of "
                             f"the same r, m; got {P.shape} and {E.shape}")
        if len(self.names) != P.shape[0] or not (np.isfinite(P).all() and np.isfinite(E).all()):
            raise ValueError("a frame bank needs one name per reference and finite arrays")
        self.points = np.ascontiguousarray(P, np.float32)
        self.embedding = np.ascontiguousarray(E, np.float32)

    def payload(self) -> dict:
        """The dict stored in a DiffusionNet checkpoint under ``"frame_bank"`` (NumPy arrays;
        the caller converts them to tensors for ``torch.save``)."""
        return {"format": BANK_FORMAT, "names": list(self.names), "points": self.points,
                "embedding": self.embedding, "up_axis": int(self.up_axis)}

    @classmethod
    def from_payload(cls, payload, source: str = "<checkpoint>") -> "FrameBank":
        if not isinstance(payload, dict) or payload.get("format") != BANK_FORMAT:
            raise ValueError(f"{source}: no frame bank (format {BANK_FORMAT!r}); build one "
                             "with `python -m canon.frame bank`")
        try:
            return cls(list(payload["names"]), _array(payload["points"]),
                       _array(payload["embedding"]), int(payload["up_axis"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{source}: damaged frame bank ({e})") from e


def _array(a) -> np.ndarray:
    """A NumPy array from a NumPy array or a torch tensor (without importing torch)."""
    return a.numpy() if hasattr(a, "numpy") and not isinstance(a, np.ndarray) else np.asarray(a)


def build_bank(embed, shapes, m: int = 1000, seed: int = 0, up_axis: int = 1) -> FrameBank:
    """A bank from reference shapes in the model's frame: ``shapes`` a list of (name, points
    (n, 3), faces (f, 3) or None), ``embed(points, faces) -> Φ (n, k)``; ``m`` seeded random
    vertices of each are kept (all when fewer)."""
    rng = np.random.default_rng(seed)
    names, pts, emb = [], [], []
    for name, P, F in shapes:
        phi = embed(P, F)
        idx = np.sort(rng.choice(len(P), min(m, len(P)), replace=False))
        if len(idx) < m:
            raise ValueError(f"reference {name}: {len(P)} points, the bank keeps {m} of each")
        names.append(str(name))
        pts.append(np.asarray(P, np.float32)[idx])
        emb.append(np.asarray(phi, np.float32)[idx])
    return FrameBank(names, np.stack(pts), np.stack(emb), up_axis)


def _kabsch(P: np.ndarray, Q: np.ndarray, w: np.ndarray):
    """The rotation R (3, 3), det +1, minimising Σ w_i |R (p_i - c_p) - s (q_i - c_q)|² over
    rotations (any s > 0), with c_p, c_q the weighted centroids."""
    w = w / w.sum()
    cp, cq = w @ P, w @ Q
    H = (P - cp).T @ ((Q - cq) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T, cp, cq


def robust_rotation(P: np.ndarray, Q: np.ndarray, steps: int = IRLS_STEPS):
    """Fit p_i -> q_i (P, Q (n, 3)) by a rotation, scale and translation, down-weighting
    outliers: IRLS with weights 1 / (1 + (e_i / median e)²). Returns (R (3, 3) with det +1,
    so that s R (p - c_p) + c_q ≈ q; the median residual in units of Q's RMS radius about its
    centroid)."""
    P, Q = np.asarray(P, np.float64), np.asarray(Q, np.float64)
    w = np.ones(len(P))
    radius = np.sqrt(np.mean(np.sum((Q - Q.mean(0)) ** 2, axis=1))) or 1.0
    for _ in range(steps):
        R, cp, cq = _kabsch(P, Q, w)
        A, B = (P - cp) @ R.T, Q - cq
        s = np.sum(w[:, None] * A * B) / max(np.sum(w[:, None] * A * A), 1e-30)
        e = np.linalg.norm(s * A - B, axis=1)
        w = 1.0 / (1.0 + (e / (np.median(e) + 1e-12 * radius)) ** 2)
    return R, float(np.median(e) / radius)


@dataclass
class FrameEstimate:
    """What the frame did to one shape: ``rotation`` (3, 3) applied as ``(x - c) @ R.T + c``
    with ``center`` c (3,) the shape's centroid, the winning ``reference`` name, its
    ``residual`` (median, in reference RMS radii) and whether that is over
    :data:`UNSURE_RESIDUAL` (``unsure``); or, with ``skipped`` the reason, the identity."""

    rotation: np.ndarray
    center: np.ndarray
    reference: str
    residual: float
    #: why the frame was not applied (the identity kept), e.g. a part; "" when it was
    skipped: str = ""

    @property
    def unsure(self) -> bool:
        return self.residual > UNSURE_RESIDUAL

    @property
    def angle_deg(self) -> float:
        """The angle of the rotation applied, in degrees."""
        c = (np.trace(self.rotation) - 1.0) / 2.0
        return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """points (n, 3) -> the same points turned into the model's frame, (n, 3) float32."""
        P = np.asarray(points, np.float64)
        return ((P - self.center) @ self.rotation.T + self.center).astype(np.float32)

    def record(self) -> dict:
        """A JSON-able record (side files of ``canon match``)."""
        if self.skipped:
            return {"skipped": self.skipped, "angle_deg": 0.0}
        return {"rotation": np.round(self.rotation, 6).tolist(), "angle_deg": round(self.angle_deg, 2),
                "reference": self.reference, "residual": round(self.residual, 4),
                "unsure": self.unsure}


def estimate_frame(phi: np.ndarray, points: np.ndarray, bank: FrameBank,
                   seed: int = 0) -> FrameEstimate:
    """The rotation into the bank's frame of a shape with embedding ``phi`` (n, k) at
    ``points`` (n, 3): each of at most :data:`QUERY_POINTS` seeded samples matched to its
    nearest bank point (embedding space, per reference), :func:`robust_rotation` per
    reference, the least residual kept."""
    from scipy.spatial import cKDTree  # scipy: the nearest-neighbour search of the fit

    P = np.asarray(points, np.float64)
    phi = np.asarray(phi, np.float32)
    if phi.shape[0] != P.shape[0] or phi.shape[1] != bank.embedding.shape[2]:
        raise ValueError(f"embedding {phi.shape} does not fit points {P.shape} and a bank of "
                         f"{bank.embedding.shape[2]}-dimensional embeddings")
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(P), min(QUERY_POINTS, len(P)), replace=False))
    best = None
    for r, name in enumerate(bank.names):
        _, j = cKDTree(bank.embedding[r]).query(phi[idx])
        R, res = robust_rotation(P[idx], bank.points[r][j])
        if best is None or res < best[1]:
            best = (R, res, name)
    return FrameEstimate(best[0], P.mean(axis=0), best[2], best[1])


def skip_reason(points: np.ndarray, faces) -> str:
    """Why the 3D frame leaves a shape as it is, or "": a point cloud (faces None or empty:
    its DiffusionNet embedding is far less sure than a mesh's, and on FAUST_r test clouds
    (with the frame of `faust_r_dn`'s second stage) the fit cost more than it gave: 9.55
    against 3.93 upright, two of 20 shapes turned over 30 degrees), or a part (an open boundary over :data:`canon.geometry.PART_BOUNDARY`
    sqrt(area): on FAUST_r test parts the fit turned half the maps wrong)."""
    if faces is None or len(faces) == 0:
        return ("a point cloud: the 3D frame needs a mesh (give the mesh, or the cloud in "
                "the model's frame: y up)")
    ratio = boundary_ratio(points, faces)
    if ratio is not None and ratio > PART_BOUNDARY:
        return (f"a part (open boundary {ratio:.2f} sqrt(area) long): the frame's "
                "references are whole bodies")
    return ""


class IntrinsicFrame:
    """A DiffusionNet model (:class:`canon.nets.numpy_forward.NumpyModel`, intrinsic input)
    with its :class:`FrameBank`. ``estimate(points, faces)`` -> :class:`FrameEstimate`
    (memoised per shape: the same points and faces are fitted once); ``__call__(points,
    faces)`` -> the points turned into the bank's frame (n, 3) float32. ``faces`` None: the
    points as a point cloud. Point clouds and parts are left as they are
    (:func:`skip_reason`)."""

    MEMO = 64

    def __init__(self, backbone, bank: FrameBank, source: str = "<frame>"):
        if getattr(backbone, "backbone", None) != "diffusionnet" \
                or backbone.net.inputs not in INTRINSIC_DN_INPUTS:
            raise ValueError(f"{source}: an intrinsic frame needs a DiffusionNet model on "
                             "intrinsic input (wks / hks)")
        self.backbone, self.bank, self.source = backbone, bank, source
        self._memo: dict[bytes, FrameEstimate] = {}

    def estimate(self, points: np.ndarray, faces=None) -> FrameEstimate:
        """What the frame does to a shape: :meth:`fit` for a whole mesh; the identity, with
        the reason, for a point cloud (faces None or empty) or a part (:func:`skip_reason`).
        Memoised by points and faces."""
        from data_tools.operators import operator_key  # scipy side: the frame's operators

        P = np.asarray(points, np.float32)
        key = operator_key(P, faces, 0)
        if key not in self._memo:
            why = skip_reason(P, faces)
            self._memo[key] = (FrameEstimate(np.eye(3), P.mean(axis=0).astype(np.float64),
                                             "", 0.0, skipped=why) if why
                               else self.fit(P, faces))
            while len(self._memo) > self.MEMO:
                self._memo.pop(next(iter(self._memo)))
        return self._memo[key]

    def fit(self, points: np.ndarray, faces=None) -> FrameEstimate:
        """:func:`estimate_frame` of the shape (n, 3) with the backbone's embedding (of the
        mesh's used vertices with ``faces``, of the points as a cloud without), whatever the
        shape: what :meth:`estimate` applies to whole meshes, and what
        ``python -m canon.frame rotations --cloud`` measures on clouds."""
        P = np.asarray(points, np.float32)
        used = P
        if faces is not None and len(faces):       # a mesh's vertices no face uses: left out
            F = np.asarray(faces, np.int64)
            keep = np.unique(F)
            if len(keep) < len(P):
                remap = np.full(len(P), -1, np.int64)
                remap[keep] = np.arange(len(keep))
                used, faces = P[keep], remap[F]
        est = estimate_frame(self.backbone.embed(used, faces=faces), used, self.bank)
        est.center = P.mean(axis=0).astype(np.float64)
        return est

    def __call__(self, points: np.ndarray, faces=None) -> np.ndarray:
        return self.estimate(points, faces).apply(points)


def frame_record(model: str) -> dict:
    """The ``"intrinsic_frame"`` record a model checkpoint stores: the DiffusionNet model
    (a shipped model's name, or a path) whose bank gives the frame."""
    return {"format": FORMAT, "model": str(model)}

"""Training configurations: one frozen dataclass, one YAML file per experiment.

A configuration is plain data. :func:`load_config` takes a preset name (a file
``canon/configs/NAME.yaml``, shipped as package data) or a path to a YAML file, and refuses unknown keys,
so a typo never silently falls back to a default. Overrides (e.g. ``--steps``) go through
:func:`dataclasses.replace`; a loaded config is never mutated.

The same dict (:func:`dataclasses.asdict`) is stored in every checkpoint, so a model knows
its architecture and the input normalisation it was trained with.

Choices the paper leaves open:

- ``rotation``: the paper augments "with random rotations applied to input data" without
  saying which. The default is a uniform rotation about the up axis (``up_axis``, y for
  SURREAL / FAUST / the synthetic humans), which keeps upright humans upright as at test
  time (``rotation_deg`` < 180 limits the turn to [-deg, deg]: a jitter for models that are
  given shapes in a canonical frame); ``"so3"`` draws uniformly from all rotations. X and Y of a pair get independent
  rotations; X_f is the mirror of the rotated X (any mirror plane gives the same ground
  truth, sym, since every reflection reverses orientation).
- ``normalize``: ``"center"`` subtracts the mean of a shape's points, in training and in
  :func:`canon.matching.api.embed`, and leaves the units as they are (the partial preset: a scale
  computed from the visible points would differ between a partial shape and the full one).
  ``"unit"`` (the full-shape presets) removes position and units: it subtracts a centroid and
  divides by an RMS radius that are both measured on a voxel thinning of the points (one
  point per occupied cell), so they depend neither on the units nor on how densely each
  region is sampled (:func:`canon.training.data.normalize_points`), and multiplies by
  ``unit_radius`` (1 by default). A model trained with ``"center"`` on shapes of one size
  (FAUST_r's are normalised per shape) can be given ``"unit"`` with ``unit_radius`` = the
  training shapes' mean RMS radius: it then sees its training scale whatever the units.
- ``scale_from`` (``normalize: unit`` only): whose RMS radius a shape X is divided by.
  ``"self"``: X's own. ``"target"``: that of the full shape Y it is matched to, while X keeps
  its own centroid. For partial shapes, whose visible part is smaller than the whole (on
  SHREC'16 a partial shape's RMS radius is 0.35-1.1 of its null shape's, median 0.71),
  ``"self"`` enlarges every part to the size of a body; ``"target"`` keeps a partial shape
  and its full shape at one scale, assuming both are in the same units (the contest's
  shapes are). Training needs pairing ``"target"``; at test time
  :func:`canon.matching.api.embed_pair` applies it.
- ``sampling``: which points a training step sees. ``"vertex"`` draws vertices uniformly;
  ``"area"`` draws them with probability proportional to their area (a third of the
  adjacent faces'), i.e. uniformly over the surface, whatever the mesh's density (the anny
  template is ~10x denser on the hands and face than on the body, FAUST_r's meshes are
  uniform).
- ``precision``: ``"float32"``, ``"bfloat16"`` (the network's forward and backward under
  :func:`torch.autocast`; the losses, the symmetry solve and the soft-map kernels stay
  float32 / float64), or ``"auto"``: bfloat16 where the CPU has native bfloat16 matrix
  units (AMX or AVX512-BF16; on CUDA, where the device supports it), float32 elsewhere,
  where bfloat16 only adds casts (measured slower on an AVX-512 CPU without them).
- ``prefetch``: batches built ahead of the training step by a background thread (0: built
  in the step). Batches depend on (seed, rank, step) alone, so it changes no number.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

CONFIG_DIR = Path(__file__).resolve().parent / "configs"

NORMS = ("none", "layer", "batch")
NORMALIZE = ("none", "center", "unit")
SCALE_FROM = ("self", "target")
SAMPLINGS = ("vertex", "area")
PRECISIONS = ("auto", "float32", "bfloat16")
ROTATIONS = ("none", "up", "so3")
LR_SCHEDULES = ("constant", "cosine")
METHODS = ("canon", "marin")
BACKBONES = ("pointnet", "diffusionnet")
DN_INPUTS = ("wks", "hks", "xyz")
#: the DN_INPUTS read from a shape's own eigenbasis: unchanged by any rigid motion, but not the
#: same on a mesh and on its point cloud (whose Laplacian differs)
INTRINSIC_DN_INPUTS = ("wks", "hks")
MARIN_STAGES = ("basis", "desc")
MARIN_DESC_LOSSES = ("fro", "transfer")


class ConfigError(ValueError):
    """A configuration file is missing, malformed, or has unknown / invalid values."""


@dataclass(frozen=True)
class Config:
    """Every setting of one training run (defaults: the paper's full-shape setting)."""

    name: str = "paper_full"
    # -- method: "canon" (this paper) or "marin" (the baseline of Marin et al. 2020, trained
    #    in two stages; canon.baselines.marin): a basis network of k outputs, then a descriptor network
    #    of marin_d outputs on the frozen basis
    method: str = "canon"
    marin_stage: str = "basis"   # MARIN_STAGES; "desc" starts from a basis run (--init)
    marin_d: int = 40            # descriptor dimension (the paper: 40; k = 20)
    marin_desc_loss: str = "fro"  # MARIN_DESC_LOSSES: stage 2's loss, ||C_est - C_gt||_F^2
    #    ("fro", the paper's) or the coordinate transfer of the soft map with C_est ("transfer")
    # -- model: BACKBONES, the paper's PointNet (canon.nets.pointnet.PointNetSeg) or DiffusionNet
    #    (canon.nets.diffusionnet: intrinsic, on each shape's operators, data_tools.operators)
    backbone: str = "pointnet"
    k: int = 50                  # embedding dimension
    dn_width: int = 128          # diffusionnet: channels C of every block
    dn_blocks: int = 4           # diffusionnet: residual blocks
    dn_inputs: str = "wks"       # diffusionnet: DN_INPUTS (wks / hks: intrinsic; xyz: coordinates)
    dn_k_eig: int = 128          # diffusionnet: eigenpairs of the spectral diffusion
    dn_dropout: float = 0.0      # diffusionnet: dropout inside each block's MLP
    dn_cloud_aug: float = 0.0    # diffusionnet: probability that a training shape is seen through
    #    its point-cloud operators (its vertices without faces), so clouds match like meshes
    width: float = 1.0           # multiplier on every hidden width of the PointNet
    norm: str = "layer"          # per-point normalisation after each hidden layer: NORMS
    # -- data
    n_points: int = 3000         # points per shape per step (symmetric-closed subsample)
    normalize: str = "center"    # input normalisation, applied in training and in embed()
    unit_radius: float = 1.0     # normalize "unit": the RMS radius the network sees
    scale_from: str = "self"     # normalize "unit": SCALE_FROM, whose RMS radius divides X
    sampling: str = "vertex"     # training subsample: SAMPLINGS (vertex: uniform; area: by area)
    scale_aug: float = 0.0       # > 0: each training shape scaled by exp(U(-a, a)) after
                                 # normalisation (with "unit": the radius the network sees varies)
    stretch_aug: float = 0.0     # > 0: each training shape stretched along each of its own
                                 # axes by an independent exp(U(-a, a)) after normalisation,
                                 # before the turn (body proportions; keeps the x-mirror)
    rotation: str = "up"         # augmentation: none | up (about the up axis) | so3
    rotation_deg: float = 180.0  # "up": angles uniform in [-deg, deg] (180: any turn)
    up_axis: int = 1             # y is up in SURREAL / FAUST / the synthetic humans
    flip_axis: int = 0           # X_f = (X - centroid) * [-1, 1, 1] for axis 0
    split: str = "train"
    whole_pairs: float = 0.0     # pairing "parts": probability that a training pair is two
                                 # whole shapes of the split's source split (not part -> whole)
    train_shapes: int = 0        # > 0: train on the split's first N shapes only (dataset
                                 # order; anny draws them i.i.d.): the data-size curves
    # -- loss: L = L_euc + lam * L_lin + gam * L_comm
    lam: float = 5.0
    gam: float = 5.0
    ridge: float = 1e-6          # relative Tikhonov term of the C_XXf least-squares solve
    # -- optimisation
    batch_size: int = 20         # pairs per step, over all ranks together
    lr: float = 1e-4
    lr_schedule: str = "constant"  # LR_SCHEDULES; see lr_at()
    lr_min: float = 0.0          # cosine: the rate reached at lr_decay_steps, kept after
    lr_decay_steps: int = 0      # cosine: steps from lr to lr_min (independent of `steps`)
    lr_warmup_steps: int = 0     # > 0: the rate rises linearly from lr/N to the schedule's
                                 # over the first N steps (0: off)
    grad_clip: float = 0.0       # > 0: gradients clipped to this global L2 norm (0: off)
    precision: str = "auto"      # PRECISIONS: the network's arithmetic in training
    prefetch: int = 2            # batches built ahead by a background thread (0: off)
    ema_decay: float = 0.0       # > 0: validate and save an exponential moving average of the
                                 # weights (w_ema <- d w_ema + (1 - d) w each step); 0: off
    steps: int = 100_000
    seed: int = 0
    # -- bookkeeping
    log_every: int = 10
    val_every: int = 1000
    val_pairs: int = 20          # deterministic subset of the val split's pairs
    ckpt_every: int = 1000
    snapshot_every: int = 0      # > 0: also keep RUN/stepN.pt every that many steps (for a
                                 # choice of checkpoint on data the run does not validate on)

    def __post_init__(self):
        checks = [
            (self.norm in NORMS, f"norm must be one of {NORMS}, got {self.norm!r}"),
            (self.normalize in NORMALIZE, f"normalize must be one of {NORMALIZE}"),
            (self.scale_from in SCALE_FROM, f"scale_from must be one of {SCALE_FROM}"),
            (self.scale_from == "self" or self.normalize == "unit",
             "scale_from 'target' needs normalize 'unit'"),
            (self.sampling in SAMPLINGS, f"sampling must be one of {SAMPLINGS}"),
            (self.precision in PRECISIONS, f"precision must be one of {PRECISIONS}"),
            (self.prefetch >= 0 and self.scale_aug >= 0, "prefetch >= 0, scale_aug >= 0"),
            (self.stretch_aug >= 0, f"stretch_aug >= 0, got {self.stretch_aug!r}"),
            (self.unit_radius > 0, "unit_radius > 0"),
            (0 <= self.rotation_deg <= 180, "0 <= rotation_deg <= 180"),
            (self.rotation in ROTATIONS, f"rotation must be one of {ROTATIONS}"),
            (self.up_axis in (0, 1, 2) and self.flip_axis in (0, 1, 2), "axes are 0, 1 or 2"),
            (self.k >= 1 and self.width > 0, "k >= 1 and width > 0"),
            (self.n_points >= 2 and self.batch_size >= 1, "n_points >= 2, batch_size >= 1"),
            (self.lam >= 0 and self.gam >= 0 and self.ridge >= 0, "lam, gam, ridge >= 0"),
            (self.lr > 0 and self.steps >= 0, "lr > 0, steps >= 0"),
            (self.lr_schedule in LR_SCHEDULES,
             f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}"),
            (self.lr_schedule != "cosine" or self.lr_decay_steps >= 1,
             "lr_schedule cosine needs lr_decay_steps >= 1"),
            (0 <= self.lr_min <= self.lr, "0 <= lr_min <= lr"),
            (self.lr_warmup_steps >= 0 and self.grad_clip >= 0,
             "lr_warmup_steps >= 0, grad_clip >= 0 (0: off)"),
            (0 <= self.ema_decay < 1, f"0 <= ema_decay < 1, got {self.ema_decay!r}"),
            (min(self.log_every, self.val_every, self.ckpt_every) >= 1, "*_every >= 1"),
            (self.snapshot_every >= 0, "snapshot_every >= 0"),
            (self.train_shapes >= 0, "train_shapes >= 0 (0: every shape of the split)"),
            (self.method in METHODS, f"method must be one of {METHODS}, got {self.method!r}"),
            (self.marin_stage in MARIN_STAGES,
             f"marin_stage must be one of {MARIN_STAGES}, got {self.marin_stage!r}"),
            (self.marin_d >= 1, "marin_d >= 1"),
            (self.marin_desc_loss in MARIN_DESC_LOSSES,
             f"marin_desc_loss must be one of {MARIN_DESC_LOSSES}, got {self.marin_desc_loss!r}"),
            (self.backbone in BACKBONES,
             f"backbone must be one of {BACKBONES}, got {self.backbone!r}"),
            (self.dn_inputs in DN_INPUTS,
             f"dn_inputs must be one of {DN_INPUTS}, got {self.dn_inputs!r}"),
            (self.dn_width >= 1 and self.dn_blocks >= 1 and self.dn_k_eig >= 2,
             "dn_width >= 1, dn_blocks >= 1, dn_k_eig >= 2"),
            (0 <= self.dn_dropout < 1, "0 <= dn_dropout < 1"),
            (0 <= self.dn_cloud_aug <= 1, "0 <= dn_cloud_aug <= 1"),
            (0 <= self.whole_pairs <= 1, "0 <= whole_pairs <= 1"),
            (self.backbone == "pointnet" or self.method == "canon",
             "the diffusionnet backbone trains method canon"),
            (self.method != "marin" or not self.uses_symmetry,
             "method marin has no symmetry terms: set lam = gam = 0"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ConfigError(f"config {self.name!r}: {msg}")

    @property
    def uses_symmetry(self) -> bool:
        """Whether the losses need X_f / Y_f (False for the "Euc. Emb." ablation)."""
        return self.lam > 0 or self.gam > 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def lr_at(self, step: int) -> float:
        """Learning rate of optimisation step ``step`` (1-based).

        ``"constant"``: ``lr``. ``"cosine"``: half a cosine from ``lr`` at step 0 to ``lr_min``
        at ``lr_decay_steps``, then ``lr_min``. With ``lr_warmup_steps`` N > 0, steps 1..N
        take the schedule's rate times step / N. A function of the step alone, so a resumed
        run continues the same schedule, and one given more ``steps`` stays at ``lr_min``.
        """
        warm = min(max(step, 1) / self.lr_warmup_steps, 1.0) if self.lr_warmup_steps else 1.0
        if self.lr_schedule == "constant":
            return self.lr * warm
        frac = min(max(step, 0) / self.lr_decay_steps, 1.0)
        rate = self.lr_min + (self.lr - self.lr_min) * 0.5 * (1.0 + math.cos(math.pi * frac))
        return rate * warm


_FIELDS = {f.name: f for f in dataclasses.fields(Config)}


def config_from_dict(d: dict, source: str = "<dict>") -> Config:
    """Build a :class:`Config` from a plain dict; unknown keys and bad types are errors."""
    if not isinstance(d, dict):
        raise ConfigError(f"{source}: expected a mapping of settings, got {type(d).__name__}")
    unknown = sorted(set(d) - set(_FIELDS))
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {unknown}; known keys are {sorted(_FIELDS)}")
    values = {}
    for key, v in d.items():
        kind = type(_FIELDS[key].default)
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, kind) or isinstance(v, bool) != (kind is bool):
            raise ConfigError(f"{source}: {key} must be {kind.__name__}, got {v!r}")
        values[key] = v
    try:
        return Config(**values)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None


def presets() -> list[str]:
    """Names of the YAML presets shipped in ``canon/configs/``."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def load_config(name_or_path: str) -> Config:
    """A preset name (``canon/configs/NAME.yaml``) or a path to a YAML file -> :class:`Config`.

    A preset without ``name`` gets its file stem as name.
    """
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = CONFIG_DIR / f"{name_or_path}.yaml"
        if not path.is_file():
            raise ConfigError(f"no preset {name_or_path!r}; presets are {presets()} "
                              "(or pass a path to a YAML file)")
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    try:
        d = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({e})") from e
    if isinstance(d, dict):
        d.setdefault("name", path.stem)
    return config_from_dict(d, source=str(path))


def apply_overrides(cfg: Config, items) -> Config:
    """``cfg`` with ``KEY=VALUE`` overrides (values parsed as YAML, checked like a file's).

    >>> apply_overrides(load_config("cpu_small"), ["lam=0", "gam=0", "name=cpu_small_euc"])
    """
    d = dataclasses.asdict(cfg)
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
        if key not in d:
            raise ConfigError(f"--set {item!r}: unknown key {key!r}; keys are {sorted(d)}")
        v = yaml.safe_load(value)
        kind = type(_FIELDS[key].default)
        if isinstance(v, str) and kind in (int, float) and "e" in v.lower():
            try:  # YAML 1.1 reads "1e-5" (exponent, no dot) as a string
                f = float(v)
            except ValueError:
                f = None
            if f is not None and math.isfinite(f) and (kind is float or f.is_integer()):
                v = kind(f)
        d[key] = v
    return config_from_dict(d, source="--set") if items else cfg

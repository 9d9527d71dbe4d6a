"""One training step and what it needs: the network a config builds (:func:`build_network`,
:func:`init_weights` from another run, widened where the widths differ), the losses of a batch
(:func:`forward_losses`), the optimiser step (:func:`train_step`), the weight average, the
numeric precision and memory settings, and the background batch prefetcher
(:class:`BatchPrefetcher`). The loop that runs the steps is :mod:`.loop`'s."""
from __future__ import annotations

import ctypes
import logging
import queue
import sys
import threading
from pathlib import Path

import torch

from ..baselines.marin import forward_losses as marin_losses
from ..config import Config
from ..losses.terms import pair_losses
from ..matching.api import CheckpointError, model_from_checkpoint, read_checkpoint
from ..nets.diffusionnet import DiffusionNet
from ..nets.marin import MarinNet
from ..nets.pointnet import PointNetSeg, widen
from .data import LIST_KEYS

log = logging.getLogger("canon.train")


def forward_losses(model, batch: dict, cfg: Config, device,
                   dtype: torch.dtype = torch.float32) -> dict:
    """Embed a batch's clouds in one forward pass and compute every loss term.

    X, (X_f,) Y, (Y_f) are stacked into one (4b, n, 3) batch (2b for the "euc" ablation) so
    that the Siamese weights see them in a single call (which DDP also needs). ``dtype``
    bfloat16 runs the network under :func:`torch.autocast` (its backward follows); the
    embeddings are cast back to float32 before the losses, which stay float32 / float64.
    ``method: marin`` configs get the baseline's stage loss (:func:`canon.baselines.marin.forward_losses`).
    """
    if cfg.method == "marin":
        return marin_losses(model, batch, cfg, device, dtype)
    keys = ("p_x", "p_xf", "p_y", "p_yf") if cfg.uses_symmetry else ("p_x", "p_y")
    b = batch["p_x"].shape[0]
    device = torch.device(device)
    with torch.autocast(device.type, dtype=torch.bfloat16, enabled=dtype == torch.bfloat16):
        if cfg.backbone == "diffusionnet":
            parts = diffusionnet_embeddings(model, batch, keys, device)
        else:
            phi = model(torch.cat([batch[k] for k in keys]).to(device, non_blocking=True))
            parts = dict(zip(keys, phi.split(b)))
    parts = {k: v.float() for k, v in parts.items()}
    t = {k: v.to(device, non_blocking=True) for k, v in batch.items()
         if k != "names" and k not in LIST_KEYS}
    return pair_losses(parts["p_x"], parts.get("p_xf"), parts["p_y"], parts.get("p_yf"),
                       t, cfg.lam, cfg.gam, cfg.ridge)


def diffusionnet_embeddings(model, batch: dict, keys, device) -> dict:
    """Φ of each shape of a diffusionnet batch, run at full resolution on the shape's
    operators (its mirror's for the ``*f`` keys: the conjugate gradient) and read at the
    subsample: {key: (b, n, k)} for each key of ``keys`` (``"p_x"``, ``"p_xf"``, ...)."""
    out = {}
    for key in keys:
        s = key[2]                                  # "x" or "y"
        rows = []
        for i, feat in enumerate(batch[f"feat_{key[2:]}"]):
            ops = batch[f"ops_{s}"][i]
            ops = (ops.mirrored() if key.endswith("f") else ops).to(device)
            phi = model(feat.to(device, non_blocking=True), ops)
            rows.append(phi[batch[f"idx_{s}"][i].to(device)])
        out[key] = torch.stack(rows)
    return out


def build_network(cfg: Config):
    """The network a config trains: :class:`PointNetSeg`, :class:`DiffusionNet` for
    ``backbone: diffusionnet``, or for ``method: marin`` the baseline's basis and
    descriptor networks (:class:`canon.nets.marin.MarinNet`)."""
    if cfg.method == "marin":
        return MarinNet.from_config(cfg)
    if cfg.backbone == "diffusionnet":
        return DiffusionNet(k=cfg.k, width=cfg.dn_width, blocks=cfg.dn_blocks,
                            inputs=cfg.dn_inputs, k_eig=cfg.dn_k_eig, dropout=cfg.dn_dropout)
    return PointNetSeg(k=cfg.k, width=cfg.width, norm=cfg.norm)


def init_weights(model: PointNetSeg, path) -> dict:
    """Load the weights of checkpoint ``path`` into ``model`` (the same architecture, or one
    an integer factor narrower, widened by :func:`canon.nets.pointnet.widen`); returns {"path",
    "step", "config_name"} of that checkpoint (and "widened_from"), kept in the new run's."""
    src = read_checkpoint(path)
    factor = _widening_factor(src["arch"], model.arch())
    if factor is None:
        raise CheckpointError(f"{path}: --init needs the same architecture, or the same one "
                              f"an integer number of times narrower (it is widened); the "
                              f"checkpoint has {src['arch']}, this config builds {model.arch()}")
    if factor == 1:
        try:
            model.load_state_dict(src["model"])
        except (RuntimeError, KeyError) as e:
            raise CheckpointError(f"{path}: cannot load its weights ({e})") from e
    else:
        narrow = model_from_checkpoint(src, path)          # its errors name the file
        try:
            wide = widen(narrow, factor)
        except ValueError as e:                            # a norm or widths it cannot tile
            raise CheckpointError(f"{path}: cannot load its weights ({e})") from e
        model.load_state_dict(wide.state_dict())
        log.info("--init %s: widened %g -> %g (the same function; canon.nets.pointnet.widen)",
                 path, src["arch"]["width"], model.width)
    origin = {"path": str(path), "step": int(src.get("step", -1)),
              "config_name": str(src["config_obj"].name)}
    if factor != 1:
        origin["widened_from"] = float(src["arch"]["width"])
    return origin


def _widening_factor(src_arch: dict, arch: dict) -> int | None:
    """1 for equal architectures, f when ``arch`` is ``src_arch`` f (integer) times as wide
    (same k and norm; see :func:`canon.nets.pointnet.widen`), else None."""
    if src_arch == arch:
        return 1
    keys = set(src_arch) | set(arch)
    if keys != {"k", "width", "norm"} or any(src_arch[k] != arch[k] for k in ("k", "norm")):
        return None
    ratio = float(arch["width"]) / float(src_arch["width"])
    f = round(ratio)
    return f if f >= 2 and abs(ratio - f) < 1e-9 else None


@torch.no_grad()
def update_average(avg: PointNetSeg, model: PointNetSeg, decay: float) -> None:
    """One step of the exponential moving average: avg <- decay avg + (1 - decay) model,
    parameter by parameter (buffers are copied)."""
    for pa, pm in zip(avg.parameters(), model.parameters()):
        pa.mul_(decay).add_(pm.detach(), alpha=1.0 - decay)
    for ba, bm in zip(avg.buffers(), model.buffers()):
        ba.copy_(bm)


def resolve_precision(precision: str, device: torch.device) -> torch.dtype:
    """The network's training dtype for a config's ``precision`` on ``device``.

    ``"auto"``: bfloat16 where the hardware multiplies bfloat16 natively (CPU: AMX or
    AVX512-BF16, read from /proc/cpuinfo; CUDA: ``torch.cuda.is_bf16_supported()``), else
    float32.
    """
    if precision == "float32":
        return torch.float32
    if precision == "bfloat16":
        return torch.bfloat16
    if device.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float32
    return torch.bfloat16 if cpu_has_native_bf16() else torch.float32


def cpu_has_native_bf16() -> bool:
    """Whether this CPU has bfloat16 matrix instructions (AMX-BF16 or AVX512-BF16)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return any(f in flags.split() for f in ("amx_bf16", "avx512_bf16"))


def keep_freed_memory() -> bool:
    """Ask glibc's allocator to serve every allocation from its heap and never give freed
    memory back (``mallopt``: M_MMAP_MAX = 0, M_TRIM_THRESHOLD = 2 GiB).

    A paper-sized step allocates and frees tensors of ~1 GB; by default each is a fresh
    ``mmap`` whose pages the kernel zeroes on first touch, every step. Keeping the memory
    halved the network's forward + backward time at the paper's size on the 2-core CPU
    (benchmarks/test_bench_train.py). Returns whether it was applied (glibc Linux only).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(-4, 0)) and bool(libc.mallopt(-1, 2 ** 31 - 1))
    except (OSError, AttributeError):
        return False


class BatchPrefetcher:
    """Builds ``sampler.batch(step)`` for the coming steps in a background thread.

    ``get(step)`` returns exactly what ``sampler.batch(step)`` returns (a batch depends on
    (seed, rank, step) alone), ``depth`` steps ahead; ``depth = 0`` builds in the caller.
    The numpy work of the sampler releases the GIL for most of its time, so it overlaps
    the step's torch work. Use as a context manager (the thread stops on exit).
    """

    def __init__(self, sampler: PairSampler, first: int, last: int, depth: int = 2):
        self.sampler, self.next, self.last, self.depth = sampler, first, last, depth
        self._queue = queue.Queue(maxsize=max(depth, 1))
        self._stop = threading.Event()
        self._thread = None
        if depth > 0 and first <= last:
            self._thread = threading.Thread(target=self._work, args=(first,), daemon=True)
            self._thread.start()

    def _work(self, step: int) -> None:
        while step <= self.last and not self._stop.is_set():
            try:
                item = (step, self.sampler.batch(step), None)
            except Exception as e:  # handed to the training thread, raised there
                item = (step, None, e)
            while not self._stop.is_set():
                try:
                    self._queue.put(item, timeout=0.1)
                    break
                except queue.Full:
                    continue
            if item[2] is not None:
                return
            step += 1

    def get(self, step: int) -> dict:
        """The batch of ``step`` (steps must be asked for in order)."""
        if self._thread is None:
            return self.sampler.batch(step)
        got, batch, err = self._queue.get()
        if err is not None:
            raise err
        if got != step:
            raise RuntimeError(f"prefetcher out of order: built step {got}, asked for {step}")
        return batch

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def train_step(net, opt, batch: dict, cfg: Config, device, dtype: torch.dtype,
               lr: float) -> dict:
    """One optimisation step: set the rate, forward, losses, backward, (clip the gradients'
    global norm at ``cfg.grad_clip`` when > 0), Adam. Returns the loss terms (detached
    scalars)."""
    for group in opt.param_groups:
        group["lr"] = lr
    terms = forward_losses(net, batch, cfg, device, dtype)
    opt.zero_grad(set_to_none=True)
    terms["loss"].backward()
    if cfg.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
    opt.step()
    return {k: v.detach() for k, v in terms.items()}

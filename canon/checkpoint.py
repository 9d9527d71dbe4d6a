"""Canon checkpoints, torch-free: read, check and resolve a model file.

One module for both inference paths (:mod:`canon.matching.api` on torch,
:mod:`canon.nets.numpy_forward` without it): the format tag and version, the one error class
(:class:`CheckpointError`), the checks every reader makes once a file is loaded
(:func:`check_checkpoint`), the torch-free reader of ``torch.save`` zip files
(:func:`load_pt`, :func:`read_checkpoint`) and the name -> file lookup of the shipped models
(:func:`resolve_model`, :mod:`canon.models`).

A checkpoint is a plain ``torch.save`` dict that loads with ``weights_only=True``::

    {"format": "canon.checkpoint", "version": 1, "config": {...Config fields...},
     "arch": {"k", "width", "norm"}, "model": state_dict, "optimizer": state_dict or None,
     "step": int, "best_val": float, "best_of": "val" | "train_loss",
     "rng": {"torch": ByteTensor, "cuda": [ByteTensor]}}

Reading without torch: the file is a zip archive holding a pickle (``<prefix>/data.pkl``)
whose tensors are rebuilt by ``torch._utils._rebuild_tensor_v2`` from storages named by
persistent ids ``("storage", <torch.FloatStorage etc.>, key, location, numel)``, the storage
bytes being the archive member ``<prefix>/data/<key>`` in the byte order of
``<prefix>/byteorder`` (little-endian when absent). :class:`_CheckpointUnpickler` maps exactly
those globals (plus ``collections.OrderedDict``) to NumPy builders and refuses every other
global, as ``torch.load(weights_only=True)`` does; a file it cannot read that way (an old
non-zip torch file, a tensor subclass, ...) raises :class:`TorchNeeded`, a file that is damaged
raises :class:`CheckpointError` naming it.
"""
from __future__ import annotations

import collections
import pickle
import zipfile
from pathlib import Path

import numpy as np

from .config import ConfigError, config_from_dict
from .models import UnknownModel, model_path

CHECKPOINT_FORMAT = "canon.checkpoint"
CHECKPOINT_VERSION = 1
#: the format tag of a frame network's payload (:mod:`canon.nets.frame`)
FRAME_FORMAT = "canon.frame"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated, not canon's, or of a different architecture.

    Defined here (torch-free), so that both inference paths raise the same class."""


class TorchNeeded(CheckpointError):
    """A checkpoint that is not damaged but holds something this torch-free reader does not
    rebuild (a legacy non-zip torch file, an unknown global in its pickle): load it with
    torch (:func:`canon.matching.api.load_model`). The message says what and names the file."""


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
    :func:`read_checkpoint` and by :func:`canon.matching.api.read_checkpoint` (torch)."""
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
    for key in SCHEDULE_KEYS.values():
        if ckpt.get(key) is not None:
            ckpt[key] = _schedule_record(ckpt[key], path, key)
    return ckpt


#: the checkpoint key of a model's own ZoomOut sizes (k0, k1, step), chosen on its validation
#: pairs, for each refinement method: two full shapes, a part matched to its whole
#: (canon.matching.refine.model_schedules)
SCHEDULE_KEYS = {"zoomout": "zoomout_schedule", "partial": "partial_schedule"}


def _schedule_record(value, path, key) -> tuple[int, int, int]:
    """A checkpoint's ``key`` (a value of :data:`SCHEDULE_KEYS`) as (k0, k1, step), or
    CheckpointError naming ``path``."""
    try:
        k0, k1, step = (int(v) for v in value)
    except (TypeError, ValueError):
        raise CheckpointError(f"{path}: {key} {value!r} is not three integers "
                              "(k0, k1, step)") from None
    if not (1 <= k0 <= k1 and step >= 1):
        raise CheckpointError(f"{path}: {key} {value!r}: need 1 <= k0 <= k1 and step >= 1")
    return k0, k1, step


def read_checkpoint(path) -> dict:
    """:func:`canon.matching.api.read_checkpoint` without torch: the checked checkpoint dict, tensors
    as NumPy arrays, ``config_obj`` the stored :class:`~canon.config.Config`. The same
    checks and messages (:func:`check_checkpoint`)."""
    path = Path(path)
    return check_checkpoint(load_pt(path), path)


def resolve_model(name_or_path):
    """A checkpoint path as given (str or Path, unchanged), or the file of a shipped model
    (:mod:`canon.models`) for a bare name such as ``"faust_r"`` that is not an existing file;
    an unknown bare name raises :class:`CheckpointError`."""
    if not isinstance(name_or_path, str):
        return name_or_path
    p = Path(name_or_path)
    if p.exists() or p.suffix or len(p.parts) != 1 or not name_or_path:
        return name_or_path
    try:
        return model_path(name_or_path)
    except UnknownModel as e:
        raise CheckpointError(f"{name_or_path}: no such checkpoint file, and {e}") from None

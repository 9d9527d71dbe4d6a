"""The errors of the prepared-data cache (:mod:`data_tools.cache`, re-exported there), in a
module of their own so that the folder lock (:mod:`data_tools.cache_lock`) raises the same
classes."""
from __future__ import annotations

from pathlib import Path


class CacheError(RuntimeError):
    """A prepared dataset is missing, of another version, or corrupt; says how to rebuild."""


class CacheEntryError(CacheError):
    """A cache file that cannot be used as it is. ``reason``: ``"missing"``, ``"stale"``
    (stored for other inputs: its key differs) or ``"corrupt"`` (unreadable, truncated, not
    an entry, or its content hash does not match)."""

    def __init__(self, path, reason: str, detail: str):
        super().__init__(f"{path}: {detail}")
        self.path, self.reason, self.detail = Path(path), reason, detail


class FolderBusy(CacheError):
    """Another process writes the folder, or (for a writer) reads it; names the folder and
    the process."""

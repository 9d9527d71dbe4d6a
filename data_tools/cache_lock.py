"""The lock of a prepared folder: one writer at a time, and no writer while another process
reads the folder.

FOLDER/.lock is held with flock(LOCK_EX) by the writer (the kernel drops it when the writer
dies, however it dies) and holds the writer's pid and command while it runs
(:func:`writer_lock`); a reader registers itself as FOLDER/.readers/PID-TOKEN for as long as it
reads (:func:`register_reader`). Both raise :class:`FolderBusy`, naming the folder and the
process, when the other side holds the folder."""
from __future__ import annotations

import fcntl
import json
import logging
import os
import secrets
import socket
import sys
import time
import weakref
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from .cache_errors import FolderBusy

log = logging.getLogger("data_tools")


LOCK_FILE = ".lock"


READERS_DIR = ".readers"


def _process_start(pid: int) -> str:
    """The start time of process ``pid`` (Linux: /proc/PID/stat field 22), so a pid reused
    by a newer process is not taken for the old one; ``""`` where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat.rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return ""


def _alive(pid: int, start: str = "") -> bool:
    """Whether process ``pid`` runs (and, where ``start`` is known, is the same process)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # someone else's process: it exists
    return not start or _process_start(pid) in ("", start)


def _holder(fd: int) -> dict:
    """What the lock file open as ``fd`` says about its writer ({} when empty)."""
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, 1 << 16).decode("utf-8", "replace").strip()
    if not text:
        return {}
    try:
        info = json.loads(text)
        return info if isinstance(info, dict) else {"pid": "?"}
    except ValueError:
        return {"pid": "?", "command": text[:200]}


def _describe(info: dict) -> str:
    """'pid N on HOST, `COMMAND`, since TIME' of a lock file's record."""
    parts = [f"pid {info.get('pid', '?')}" + (f" on {info['host']}" if info.get("host") else "")]
    if info.get("command"):
        parts.append(f"`{info['command']}`")
    if info.get("since"):
        parts.append(f"since {info['since']}")
    return ", ".join(parts)


def _reader_marks(folder: Path) -> list[tuple[Path, dict]]:
    """The reader marks of ``folder``: (path, record) pairs."""
    d = Path(folder) / READERS_DIR
    out = []
    if d.is_dir():
        for p in sorted(d.iterdir()):
            try:
                out.append((p, json.loads(p.read_text())))
            except (OSError, ValueError):
                out.append((p, {}))
    return out


def _folder_id(folder: Path) -> list[int]:
    st = os.stat(folder)
    return [st.st_dev, st.st_ino]


def _other_readers(folder: Path) -> list[dict]:
    """The live processes other than this one that read ``folder`` (their marks' records);
    marks of dead processes, or copied from another folder, are deleted (so: only under the
    writer lock)."""
    me, ident, live = os.getpid(), _folder_id(folder), []
    for path, rec in _reader_marks(folder):
        pid = rec.get("pid")
        if not isinstance(pid, int) or rec.get("folder") != ident or not _alive(
                pid, rec.get("start", "")):
            path.unlink(missing_ok=True)
        elif pid != me:
            live.append(rec)
    return live


def _open_lock(folder: Path, write: bool) -> int | None:
    """The lock file's descriptor; a reader of a folder it may not write gets ``None``."""
    path = Path(folder) / LOCK_FILE
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        if write:
            raise
    try:
        return os.open(path, os.O_RDONLY)
    except OSError:
        return None


def _take(fd: int, folder: Path, exclusive: bool) -> dict:
    """flock the lock file ``fd`` without waiting (exclusive: a writer; shared: a reader
    checking in); returns the record of a writer that did not finish ({} if none). Raises
    :class:`FolderBusy` naming the writer that holds the lock."""
    try:
        fcntl.flock(fd, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB)
    except BlockingIOError:
        what = "another writer holds its lock" if exclusive else "being written"
        then = " or write to another folder" if exclusive else ""
        raise FolderBusy(f"{folder}: {what} ({_describe(_holder(fd))}); wait for it to "
                         f"finish{then}") from None
    return _holder(fd)


@contextmanager
def writer_lock(folder, command: str = "") -> Iterator[None]:
    """Hold the writer lock of ``folder`` for the ``with`` block: one writer at a time, and
    none while another process reads the folder.

    Raises :class:`FolderBusy`, naming the folder and the other process (pid, command,
    start), when another writer holds the lock or another process has the folder open
    through :class:`PreparedDataset` (or :func:`register_reader`). The lock is an ``flock``
    on ``folder/.lock``, so it ends with its holder however that ends; the file keeps the
    holder's record until the block completes, so a writer that was killed (or raised) is
    reported: the next writer takes its lock over with a one-line warning naming its pid,
    and readers warn that the folder may be incomplete. ``command``: what the record names
    (default: this process's command line). Readers in this process are not in the way.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    fd = _open_lock(folder, write=True)
    try:
        previous = _take(fd, folder, exclusive=True)
        if previous:
            log.warning("%s: its last writer (%s) did not finish; taking over its lock",
                        folder, _describe(previous))
        readers = _other_readers(folder)
        if readers:
            raise FolderBusy(f"{folder}: read by " + "; ".join(_describe(r) for r in readers)
                             + " (a training or evaluation run?); stop it first or write to "
                             "another folder")
        record = {"pid": os.getpid(), "host": socket.gethostname(),
                  "command": command or " ".join(sys.argv),
                  "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        yield
        os.ftruncate(fd, 0)  # finished: nothing to report
    finally:
        os.close(fd)  # releases the flock


class ReaderMark:
    """This process's mark as a reader of a folder (:func:`register_reader`); ``close()``
    (or garbage collection, or the end of the process) removes it."""

    def __init__(self, path: Path):
        self.path = path
        self._finalizer = weakref.finalize(self, _unmark, path, os.getpid())

    def close(self) -> None:
        self._finalizer()


def _unmark(path: Path, pid: int) -> None:
    if os.getpid() != pid:  # a forked child's copy: the mark is its parent's
        return
    try:
        path.unlink()
    except OSError:
        pass


def register_reader(folder) -> ReaderMark | None:
    """Mark this process as a reader of ``folder`` (a writer refuses to start while the
    mark is there); raises :class:`FolderBusy` when a writer holds the folder's lock now.
    Returns ``None`` where the folder cannot be written (a read-only copy: no writer can
    change it under this process either).

    The check and the mark happen under a shared ``flock`` of ``folder/.lock``, so a writer
    either sees the mark or the reader sees the writer. A writer that did not finish is
    reported with a one-line warning (the folder may be incomplete).
    """
    folder = Path(folder)
    fd = _open_lock(folder, write=False)
    if fd is None:
        return None
    try:
        unfinished = _take(fd, folder, exclusive=False)
        if unfinished:
            log.warning("%s: its last writer (%s) did not finish: the folder may be "
                        "incomplete; rerun that command to complete it", folder,
                        _describe(unfinished))
        pid = os.getpid()
        path = folder / READERS_DIR / f"{pid}-{secrets.token_hex(4)}"
        record = {"pid": pid, "start": _process_start(pid), "folder": _folder_id(folder),
                  "command": " ".join(sys.argv)[:300],
                  "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        try:
            path.parent.mkdir(exist_ok=True)
            path.write_text(json.dumps(record))
        except OSError:
            return None
        return ReaderMark(path)
    finally:
        os.close(fd)

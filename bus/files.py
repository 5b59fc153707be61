"""Durable file writes: every file the stack keeps (links, planner cache, calibration, launcher state) goes here.

    write_atomic(path, data)            bytes or text, all or nothing
    with atomic_open(path) as fh: ...   any writer (np.savez(fh, ...), json.dump(..., fh)); all or nothing
    save_npz(path, **arrays)            np.savez through atomic_open

A reader sees the old file or the new one, never half of one, and after the call returns the new one
survives a power cut: the data goes to a temporary file in the same directory (a rename never crosses
file systems), which is flushed and fsynced, renamed over `path` (os.replace, atomic on POSIX), and then
the directory is fsynced so the rename itself is on disk. A failure (disk full, permission) removes the
temporary file, leaves the old file as it was and raises the OSError for the caller to report and retry.

Pure standard library plus numpy: cognition/, planner/, services/ and deploy/ all import it (bus/ is the
one package every writer may import; it pulls in neither zenoh nor SAPIEN from here).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO


def _fsync_dir(directory: Path) -> None:
    """Make a rename in `directory` durable (some file systems cannot open a directory: then skip)."""
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """A file to write `path`'s new content into; it replaces `path` only when the block ends normally.

    `mode` is "wb" or "w" (text, UTF-8). Parent directories are created. On an exception inside the
    block, or a failure to write or sync, the temporary file is removed and `path` keeps its old content.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open: mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


def write_atomic(path: str | os.PathLike, data: bytes | str) -> Path:
    """Replace `path` with `data` (bytes, or text written as UTF-8) all or nothing; returns the path."""
    with atomic_open(path, "w" if isinstance(data, str) else "wb") as fh:
        fh.write(data)
    return Path(path)


def save_npz(path: str | os.PathLike, **arrays) -> Path:
    """np.savez(`arrays`) to `path` all or nothing (the name is kept as given: no ".npz" appended)."""
    import numpy as np

    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return Path(path)

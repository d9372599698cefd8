"""Atomic file writes: readers see the old file or the whole new one, never a torn one."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is flushed to disk, given the usual
    permissions (0o666 less the umask, unlike mkstemp's 0o600) and renamed onto ``path``.
    On error the temporary file is removed and ``path`` is left as it was.

    For writers that open the file themselves (h5py, matplotlib, safetensors)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator:
    """Open a file for writing that appears at ``path`` only once it is complete.

    >>> with atomic_write("out.json", "w") as f:
    ...     f.write("{}")
    """
    if not mode.startswith("w"):
        raise ValueError(f"atomic_write opens for writing ('w' or 'wb'), got mode {mode!r}")
    with atomic_path(path) as tmp, open(tmp, mode) as f:
        yield f
        f.flush()

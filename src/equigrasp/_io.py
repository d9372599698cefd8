"""Files: atomic writes (readers see the old file or the whole new one, never a torn one) and
versioned JSON documents read with clear errors."""

from __future__ import annotations

import contextlib
import json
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


def remove_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporaries :func:`atomic_path` leaves in ``folder`` (``.<name>.<random>.tmp``;
    not in its subfolders) when its process is killed mid-write; returns them. Call it only where
    no other process is writing into ``folder`` (a run's own folders, as the run starts)."""
    folder = Path(folder)
    stale = [p for p in folder.glob(".*.tmp") if p.is_file()] if folder.is_dir() else []
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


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


def read_document(path: str | os.PathLike, fmt: str, version: int, *, kind: str, missing: str,
                  fix: str = "") -> dict:
    """A versioned equigrasp JSON document ``{"format": fmt, "version": v <= version, ...}``, or
    a clear :class:`~equigrasp.errors.InvalidInputError`.

    ``kind``: what it is, for the messages ("dataset index");
    ``missing``: what to do when the file is not there; ``fix``: appended to the unreadable and
    foreign-file messages (e.g. "; rewrite it with save_splits")."""
    from equigrasp.errors import InvalidInputError, require

    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(f"{path} not found: {missing}")
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"{path} is not valid JSON ({exc}){fix}") from None
    require(isinstance(doc, dict) and doc.get("format") == fmt, f"{path} is not an equigrasp {kind} (format {fmt!r}){fix}")
    require(int(doc.get("version", 0)) <= version,
            f"{path}: {kind} version {doc.get('version')} is newer than this equigrasp reads; upgrade")
    return doc

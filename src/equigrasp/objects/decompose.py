"""Convex decomposition (CoACD) for simulation, cached on disk.

The cache lives in ``cache_dir()/convex`` (:func:`cache_dir`: ``$EQUIGRASP_CACHE``, else
``$XDG_CACHE_HOME/equigrasp``, else ``~/.cache/equigrasp``), one ``.npz`` per (mesh, parameters,
coacd version), keyed by a SHA-256 over the float64 vertex array and the int64 face array (each as name, dtype, shape, then bytes, so no two meshes share the
hashed stream) and the parameters. Files are written with :func:`equigrasp._io.atomic_write`
(a temporary file in the same folder, renamed into place), so concurrent workers never read
half a file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import trimesh

from equigrasp._io import atomic_write
from equigrasp.errors import InvalidInputError

CACHE_ENV = "EQUIGRASP_CACHE"


@dataclasses.dataclass(frozen=True)
class DecompositionParams:
    """CoACD settings (``coacd.run_coacd`` keyword arguments); part of the cache key.

    ``threshold`` is CoACD's concavity bound (smaller: more, tighter parts). The defaults are
    CoACD's own, with the seed fixed so a decomposition is reproducible.
    """

    threshold: float = 0.05
    max_convex_hull: int = -1
    preprocess_mode: str = "auto"
    preprocess_resolution: int = 50
    resolution: int = 2000
    mcts_nodes: int = 20
    mcts_iterations: int = 150
    mcts_max_depth: int = 3
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.01 <= self.threshold <= 1.0:
            raise InvalidInputError(f"threshold={self.threshold} must lie in [0.01, 1] (CoACD concavity bound)")
        if self.preprocess_mode not in ("auto", "on", "off"):
            raise InvalidInputError(f"preprocess_mode={self.preprocess_mode!r}; use 'auto', 'on' or 'off'")


def cache_dir() -> Path:
    """The cache root: ``$EQUIGRASP_CACHE`` if set, else ``$XDG_CACHE_HOME/equigrasp``, else
    ``~/.cache/equigrasp``."""
    root = os.environ.get(CACHE_ENV)
    if root:
        return Path(root).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "equigrasp"


def decomposition_key(mesh: trimesh.Trimesh, params: DecompositionParams) -> str:
    """Hex SHA-256 of the mesh arrays (dtype, shape and bytes), the parameters and the coacd version."""
    digest = hashlib.sha256()
    _hash_array(digest, "vertices", np.ascontiguousarray(mesh.vertices, dtype=np.float64))
    _hash_array(digest, "faces", np.ascontiguousarray(mesh.faces, dtype=np.int64))
    settings = dict(dataclasses.asdict(params), coacd=_coacd_version())
    digest.update(json.dumps(settings, sort_keys=True).encode())
    return digest.hexdigest()


def _hash_array(digest, name: str, array: np.ndarray) -> None:
    """Feed ``name``, dtype and shape, then the bytes: arrays that differ in any of them differ in
    the hashed stream (bytes alone could be split between two arrays in more than one way)."""
    digest.update(f"{name}:{array.dtype.str}:{array.shape};".encode())
    digest.update(array.tobytes())


def coacd_parts(mesh: trimesh.Trimesh, params: DecompositionParams | None = None) -> list[trimesh.Trimesh]:
    """Convex parts of ``mesh`` from CoACD, read from / written to the disk cache.

    Args:
        mesh: closed mesh in metres, in the object frame.
        params: CoACD settings; None means :class:`DecompositionParams` defaults.

    Returns:
        Convex meshes in the same frame as ``mesh``.
    """
    params = params or DecompositionParams()
    path = cache_dir() / "convex" / f"{decomposition_key(mesh, params)}.npz"
    cached = _read(path)
    if cached is not None:
        return cached
    parts = _run_coacd(mesh, params)
    _write(path, parts)
    return parts


def _run_coacd(mesh: trimesh.Trimesh, params: DecompositionParams) -> list[trimesh.Trimesh]:
    import coacd

    coacd.set_log_level("error")
    result = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)),
        **dataclasses.asdict(params),
    )
    return [trimesh.Trimesh(vertices=v, faces=f, process=False) for v, f in result]


def _read(path: Path) -> list[trimesh.Trimesh] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            count = int(data["count"])
            return [
                trimesh.Trimesh(vertices=data[f"v{i}"], faces=data[f"f{i}"], process=False) for i in range(count)
            ]
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        return None  # unreadable entry: recompute and overwrite


def _write(path: Path, parts: list[trimesh.Trimesh]) -> None:
    arrays = {"count": np.array(len(parts))}
    for i, part in enumerate(parts):
        arrays[f"v{i}"] = np.asarray(part.vertices, dtype=np.float64)
        arrays[f"f{i}"] = np.asarray(part.faces, dtype=np.int64)
    with atomic_write(path, "wb") as stream:
        np.savez(stream, **arrays)


def _coacd_version() -> str:
    try:
        return importlib.metadata.version("coacd")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"

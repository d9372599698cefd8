"""Read pickled ``.npy`` object arrays (DexGraspNet) without running arbitrary code.

``np.save(..., allow_pickle=True)`` writes a ``.npy`` header followed by a pickle of the array.
A plain unpickle would call any global the file names (``os.system`` included), so the payload
is read by :class:`RestrictedUnpickler`, whose ``find_class`` admits only the few globals a
NumPy object array of dicts needs (listed in /work/shared/REFERENCE.md, DexGraspNet). Anything
else is refused with :class:`InvalidInputError` naming the global; nothing is executed.
"""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path

import numpy as np
import numpy.lib.format as npy_format

from equigrasp.errors import InvalidInputError


def _numpy_multiarray():
    try:  # NumPy 2 moved numpy.core to numpy._core; importing numpy.core warns there.
        from numpy._core import multiarray
    except ImportError:  # pragma: no cover - NumPy 1
        from numpy.core import multiarray
    return multiarray


_MULTIARRAY = _numpy_multiarray()
_NUMPY_ALLOWED = {
    ("multiarray", "_reconstruct"): _MULTIARRAY._reconstruct,
    ("multiarray", "scalar"): _MULTIARRAY.scalar,
}
_BUILTINS_ALLOWED = {"dict": dict, "list": list, "str": str, "float": float, "int": int}


def allowed_global(module: str, name: str) -> object | None:
    """The object for an admitted pickle global ``module.name``, or None if it is refused.

    Admitted: ``numpy.ndarray``, ``numpy.dtype``, ``numpy.core.multiarray._reconstruct`` and
    ``.scalar`` (and the ``numpy._core`` spellings of NumPy 2 files), builtins dict, list, str,
    float and int."""
    if module == "numpy" and name in ("ndarray", "dtype"):
        return getattr(np, name)
    for prefix in ("numpy.core.", "numpy._core."):
        if module.startswith(prefix):
            return _NUMPY_ALLOWED.get((module[len(prefix):], name))
    if module in ("builtins", "__builtin__"):
        return _BUILTINS_ALLOWED.get(name)
    return None


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only :func:`allowed_global` names; ``source`` names the file."""

    def __init__(self, file, *, source: str = "pickle"):
        super().__init__(file)
        self.source = source

    def find_class(self, module: str, name: str) -> object:
        found = allowed_global(module, name)
        if found is None:
            raise InvalidInputError(
                f"{self.source}: refused to load pickled global {module}.{name}; only NumPy "
                "arrays, dtypes, scalars and builtin dicts/lists/str/float/int are admitted. "
                "Re-save the data as plain arrays (e.g. np.savez without objects) if it is yours")
        return found

    def persistent_load(self, pid):
        raise InvalidInputError(f"{self.source}: refused a pickle persistent id; not a plain array file")


def load_npy(path: str | os.PathLike) -> np.ndarray:
    """Read a ``.npy`` file; object arrays go through :class:`RestrictedUnpickler`.

    Raises InvalidInputError for a missing, truncated or corrupt file, or one that needs a
    pickled global outside the whitelist."""
    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(f"{path} does not exist; pass a DexGraspNet .npy file or folder")
    data = path.read_bytes()
    stream = io.BytesIO(data)
    try:
        version = npy_format.read_magic(stream)
        header = (npy_format.read_array_header_1_0 if version == (1, 0)
                  else npy_format.read_array_header_2_0)(stream)
    except (ValueError, OSError, SyntaxError) as exc:
        raise InvalidInputError(f"{path} is not a .npy file ({exc}); expected np.save output") from None
    shape, _fortran_order, dtype = header
    if not dtype.hasobject:
        try:
            return np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise InvalidInputError(f"{path}: corrupt .npy array ({exc})") from None
    try:
        array = RestrictedUnpickler(stream, source=str(path)).load()
    except InvalidInputError:
        raise
    except Exception as exc:  # noqa: BLE001 - garbled pickle streams raise many types
        raise InvalidInputError(f"{path}: corrupt pickled .npy payload ({type(exc).__name__}: {exc})") from None
    if not isinstance(array, np.ndarray) or array.shape != tuple(shape):
        raise InvalidInputError(f"{path}: the pickled payload is not the {shape} array its header declares")
    return array

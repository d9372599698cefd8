"""Read pickled ``.npy`` object arrays (DexGraspNet) without running arbitrary code.

``np.save(..., allow_pickle=True)`` writes a ``.npy`` header followed by a pickle of the array.
A plain unpickle would call any global the file names (``os.system`` included), so the payload
is read by :class:`RestrictedUnpickler`, whose ``find_class`` admits only the few globals a
NumPy object array of dicts needs (listed in /work/shared/REFERENCE.md, DexGraspNet). Anything
else is refused with :class:`InvalidInputError` naming the global; nothing is executed.

Sizes are bounded before anything is allocated: the arrays of one file may take at most
:data:`BYTES_PER_FILE_BYTE` bytes of memory per byte of the file, all together (an element
of a pickled array costs at least one byte of the stream, and an object element takes an
8-byte pointer), so a few hundred bytes cannot declare gigabytes. The header's shape is checked
the same way, and every array the payload builds (``_reconstruct`` and the ``__setstate__`` that
gives it its real shape) is charged to the file's budget first; ``numpy.ndarray`` cannot be
called directly.
"""

from __future__ import annotations

import io
import math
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
BYTES_PER_FILE_BYTE = 8


class _Budget:
    """The bytes of array memory one file may still allocate; ``source`` names it in errors."""

    def __init__(self, max_bytes: int, source: str):
        self.left = max_bytes
        self.source = source

    def spend(self, shape: object, dtype: object) -> None:
        """Charge an array of ``shape`` and ``dtype`` to the budget, or refuse it (nothing allocated)."""
        shape = (shape,) if isinstance(shape, int) else shape
        if not isinstance(shape, tuple) or not all(isinstance(n, int) and n >= 0 for n in shape):
            raise InvalidInputError(f"{self.source}: an array has shape {shape!r}; not a plain array file")
        nbytes = math.prod(shape) * np.dtype(dtype).itemsize
        if nbytes > self.left:
            raise InvalidInputError(
                f"{self.source}: an array declares shape {shape} ({nbytes:,} bytes), more than a file of "
                f"this size can hold (at most {BYTES_PER_FILE_BYTE} bytes of arrays per byte of file, the raw "
                "data's size for a plain array); the file is corrupt or hostile")
        self.left -= nbytes


class _BoundedArray(np.ndarray):
    """What a pickle's ``numpy.ndarray`` resolves to: built only by :func:`_reconstruct` with a
    budget, and :meth:`__setstate__` charges the real shape to it before NumPy allocates."""

    def __new__(cls, *args, **kwargs):
        raise pickle.UnpicklingError("refused to call numpy.ndarray directly; not a plain array file")

    def __setstate__(self, state):
        budget = self.__dict__.get("budget")  # None: a copy made after loading, not the file's
        if budget is not None:
            if not isinstance(state, tuple) or len(state) not in (4, 5):
                raise pickle.UnpicklingError(f"an ndarray state must be a 4- or 5-tuple, got {type(state).__name__}")
            budget.spend(*state[-4:-2])
        super().__setstate__(state)


def _reconstruct(budget: _Budget):
    """``multiarray._reconstruct`` that charges ``budget`` first and builds a :class:`_BoundedArray`."""

    def reconstruct(subtype, shape, dtype):
        if subtype is not _BoundedArray:
            raise InvalidInputError(f"{budget.source}: refused _reconstruct of {subtype!r}; not a plain array file")
        budget.spend(shape, dtype)
        array = _MULTIARRAY._reconstruct(_BoundedArray, shape, dtype)
        array.budget = budget
        return array

    return reconstruct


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
    """An unpickler that resolves only :func:`allowed_global` names; ``source`` names the file.

    Arrays are bounded by ``file_bytes`` (the file's size; see the module): ``numpy.ndarray``
    and ``_reconstruct`` resolve to checked stand-ins, and :meth:`load` returns plain arrays."""

    def __init__(self, file, *, source: str = "pickle", file_bytes: int):
        super().__init__(file)
        self.source = source
        self.budget = _Budget(BYTES_PER_FILE_BYTE * file_bytes, source)

    def load(self) -> object:
        loaded = super().load()
        return loaded.view(np.ndarray) if isinstance(loaded, _BoundedArray) else loaded

    def find_class(self, module: str, name: str) -> object:
        found = allowed_global(module, name)
        if found is np.ndarray:
            return _BoundedArray
        if found is _MULTIARRAY._reconstruct:
            return _reconstruct(self.budget)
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
    _Budget(BYTES_PER_FILE_BYTE * len(data) if dtype.hasobject else len(data), str(path)).spend(shape, dtype)
    if not dtype.hasobject:
        try:
            return np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise InvalidInputError(f"{path}: corrupt .npy array ({exc})") from None
    try:
        array = RestrictedUnpickler(stream, source=str(path), file_bytes=len(data)).load()
    except InvalidInputError:
        raise
    except Exception as exc:  # noqa: BLE001 - garbled pickle streams raise many types
        raise InvalidInputError(f"{path}: corrupt pickled .npy payload ({type(exc).__name__}: {exc})") from None
    if not isinstance(array, np.ndarray) or array.shape != tuple(shape):
        raise InvalidInputError(f"{path}: the pickled payload is not the {shape} array its header declares")
    return array

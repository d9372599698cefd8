"""Exceptions that tell the user what to fix.

Every error raised on bad user input derives from :class:`EquigraspError`, so a CLI can print
the message without a traceback. Messages name the offending value and the fix.
"""

from __future__ import annotations

import numbers


class EquigraspError(Exception):
    """Base class of equigrasp's own errors (bad input, missing assets, bad files)."""


class InvalidInputError(EquigraspError, ValueError):
    """An argument, array, mesh or file content is unusable (NaN, empty, wrong shape, wrong units)."""


class UnknownNameError(EquigraspError, KeyError):
    """A registry lookup failed; the message lists the registered names."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable.
        return str(self.args[0]) if self.args else ""


class MissingExtraError(EquigraspError, ImportError):
    """An optional asset package is not installed; the message names the pip extra."""


def require(condition: bool, message: str) -> None:
    """Raise :class:`InvalidInputError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise InvalidInputError(message)


def require_int(value: object, name: str, minimum: int = 1, maximum: int | None = None) -> int:
    """``value`` as an int if it is an integer (Python or NumPy, not a bool) in ``[minimum,
    maximum]`` (no upper bound for None); else :class:`InvalidInputError` saying ``"<name> must
    be an integer >= <minimum>, got <value>"`` (``"in [<minimum>, <maximum>]"`` with a maximum).
    The one check of integer settings."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum \
            or (maximum is not None and value > maximum):
        bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise InvalidInputError(f"{name} must be an integer {bound}, got {value!r}")
    return int(value)

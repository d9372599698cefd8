"""Hand models: ``get_hand(name) -> HandModel`` for ``shadow``, ``allegro``, ``leap``, ``panda``.

Each hand is built on first use (a fraction of a second to about a second) and cached per
name. See :class:`~equigrasp.hands.model.HandModel` for the grasp convention.
"""

from __future__ import annotations

import functools
import importlib

from equigrasp.errors import UnknownNameError
from equigrasp.hands.model import HandModel
from equigrasp.hands.pose import HandPose
from equigrasp.hands.spec import HandSpec

# registry name -> module defining SPEC; shadow first (the default hand)
_MODULES = {"shadow": "shadow", "allegro": "allegro", "leap": "leap", "panda": "panda"}

__all__ = ["HandModel", "HandPose", "HandSpec", "get_hand", "get_spec", "hand_names"]


def hand_names() -> tuple[str, ...]:
    """Registered hand names, the default (``"shadow"``) first."""
    return tuple(_MODULES)


def get_spec(name: str) -> HandSpec:
    """The declaration of hand ``name``; raises UnknownNameError listing the registered names."""
    if name not in _MODULES:
        raise UnknownNameError(f"unknown hand {name!r}; registered hands: {', '.join(hand_names())}")
    return importlib.import_module(f"equigrasp.hands.{_MODULES[name]}").SPEC


@functools.lru_cache(maxsize=None)
def get_hand(name: str) -> HandModel:
    """The (cached) model of hand ``name``.

    Raises:
        UnknownNameError: ``name`` is not registered (the message lists the names).
        MissingExtraError: the package with the hand's model files is not installed (the
            message names the pip extra, e.g. ``equigrasp[leap]``).
    """
    return HandModel(get_spec(name))

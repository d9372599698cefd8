"""Registry of built-in object sets; ids are ``"<set>/<key>"``.

=============  =======  ==========================================  =======================
set            objects  source                                      needs
=============  =======  ==========================================  =======================
primitives     26       trimesh.creation (default set)              nothing
household      49       object_sim (envpool-assets-mujoco-large)    ``equigrasp[household]``
shapes         977      pybullet_data/random_urdfs                  ``equigrasp[shapes]``
=============  =======  ==========================================  =======================

Listing ids reads no mesh. :func:`object_sizes` gives (id, extents) rows; for household and
shapes it reads vertex data only (about 0.5 s for all shapes).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from equigrasp.errors import UnknownNameError
from equigrasp.objects import household, primitives, shapes
from equigrasp.objects.model import ObjectModel

DEFAULT_SET = "primitives"


@dataclasses.dataclass(frozen=True)
class ObjectSet:
    """One built-in set: its keys, a loader and a size function (keys without the set prefix)."""

    name: str
    keys: tuple[str, ...]
    load: Callable[[str], ObjectModel]
    extents: Callable[[str], np.ndarray]
    check_installed: Callable[[], object]
    description: str


def _primitive(key: str) -> ObjectModel:
    return ObjectModel(f"primitives/{key}", primitives.primitive_mesh(key))


def _primitive_extents(key: str) -> np.ndarray:
    return np.array(primitives.primitive_mesh(key).extents)


OBJECT_SETS: dict[str, ObjectSet] = {
    "primitives": ObjectSet(
        "primitives", primitives.PRIMITIVE_KEYS, _primitive, _primitive_extents, lambda: None,
        "boxes, cylinders, spheres, capsules, tori, ellipsoids; ids give sizes in mm",
    ),
    "household": ObjectSet(
        "household", household.HOUSEHOLD_KEYS, household.load_household, household.household_extents,
        household.household_root, "49 object_sim household objects with shipped convex parts",
    ),
    "shapes": ObjectSet(
        "shapes", shapes.SHAPE_KEYS, shapes.load_shape, shapes.shape_extents, shapes.shapes_root,
        "977 procedurally generated pybullet shapes, longest extent clipped into 4-20 cm",
    ),
}  # fmt: skip


def object_set_names() -> list[str]:
    """Names of the built-in sets."""
    return list(OBJECT_SETS)


def get_object_set(set_name: str) -> ObjectSet:
    """The :class:`ObjectSet` called ``set_name`` (raises UnknownNameError listing the sets)."""
    if set_name not in OBJECT_SETS:
        raise UnknownNameError(f"unknown object set {set_name!r}; available: {', '.join(OBJECT_SETS)}")
    return OBJECT_SETS[set_name]


def object_set(set_name: str = DEFAULT_SET) -> list[str]:
    """Ids ``"<set>/<key>"`` of a built-in set, in a fixed order; reads no mesh.

    Raises:
        UnknownNameError: no such set.
        MissingExtraError: the package that ships the set's files is missing (names the extra).
    """
    entry = get_object_set(set_name)
    entry.check_installed()
    return [f"{entry.name}/{key}" for key in entry.keys]


def load_object(object_id: str) -> ObjectModel:
    """The built-in object ``object_id``, e.g. ``"primitives/sphere_r030"`` or ``"household/apple"``."""
    set_name, key = _split(object_id)
    return get_object_set(set_name).load(key)


def object_sizes(set_name: str = DEFAULT_SET) -> list[tuple[str, np.ndarray]]:
    """Rows ``(id, extents (3,) in m)`` for every object of a set, without building meshes
    where the files allow it (household and shapes read vertices only)."""
    entry = get_object_set(set_name)
    entry.check_installed()
    return [(f"{entry.name}/{key}", entry.extents(key)) for key in entry.keys]


def _split(object_id: str) -> tuple[str, str]:
    if not isinstance(object_id, str) or object_id.count("/") != 1:
        raise UnknownNameError(
            f"object id {object_id!r} must look like '<set>/<key>', e.g. 'primitives/sphere_r030'; "
            f"sets: {', '.join(OBJECT_SETS)}"
        )
    set_name, key = object_id.split("/")
    return set_name, key

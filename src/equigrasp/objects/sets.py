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

**Scaled instances.** An id may carry a scale suffix, ``"<set>/<key>@<scale>"`` with the scale
written with exactly two decimals in [0.25, 4.00], e.g. ``"shapes/000@0.80"``: the base object
scaled about its object frame origin (:meth:`ObjectModel.scaled`: its convex parts are the
base's, scaled the same way). ``@1.00`` is refused: the base id is the one canonical id of the
unscaled object, so a dataset never holds one object under two names. :func:`split_scale` and
:func:`scaled_object_id` convert between the two forms.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Callable

import numpy as np

from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.objects import household, primitives, shapes
from equigrasp.objects.model import ObjectModel

DEFAULT_SET = "primitives"
SCALE_RANGE = (0.25, 4.0)
_SCALE_FORM = ("'<set>/<key>@<scale>' with the scale written with exactly 2 decimals in [0.25, 4.00] "
               "and not 1.00, e.g. 'shapes/000@0.80'")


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
    """The built-in object ``object_id``, e.g. ``"primitives/sphere_r030"``, ``"household/apple"``
    or a scaled instance ``"shapes/000@0.80"`` (named by its full id)."""
    base_id, scale = split_scale(object_id)
    set_name, key = _split(base_id)
    obj = get_object_set(set_name).load(key)
    return obj if scale == 1.0 else obj.scaled(scale, name=object_id)


def object_extents(object_id: str) -> np.ndarray:
    """(3,) axis-aligned extents (m) of a built-in object or scaled instance, without building its
    mesh where the set allows it (see :func:`object_sizes`)."""
    base_id, scale = split_scale(object_id)
    set_name, key = _split(base_id)
    entry = get_object_set(set_name)
    entry.check_installed()
    if key not in entry.keys:
        raise UnknownNameError(f"no object {base_id!r} in set {set_name!r}; see `equigrasp objects --set {set_name}`")
    return scale * np.asarray(entry.extents(key), dtype=np.float64)


def split_scale(object_id: str) -> tuple[str, float]:
    """``(base id, scale)`` of an object id: ``"shapes/000@0.80"`` -> ``("shapes/000", 0.8)``,
    ``"shapes/000"`` -> ``("shapes/000", 1.0)``.

    Raises:
        InvalidInputError: a suffix that is not 2 decimals in [0.25, 4.00], or ``@1.00`` (the
            base id is the canonical id of the unscaled object).
    """
    if not isinstance(object_id, str):
        raise InvalidInputError(f"object id must be a string, got {object_id!r}")
    base_id, sep, suffix = object_id.partition("@")
    if not sep:
        return object_id, 1.0
    if not re.fullmatch(r"\d\.\d\d", suffix) or not SCALE_RANGE[0] <= float(suffix) <= SCALE_RANGE[1]:
        raise InvalidInputError(f"object id {object_id!r}: a scaled instance is written {_SCALE_FORM}")
    if suffix == "1.00":
        raise InvalidInputError(f"object id {object_id!r} is the unscaled object: write {base_id!r} "
                                "(the base id is its one canonical id)")
    return base_id, float(suffix)


def scaled_object_id(base_id: str, scale: float) -> str:
    """The id of ``base_id`` at ``scale`` (rounded to 2 decimals): ``base_id`` itself at 1.00,
    else ``f"{base_id}@{scale:.2f}"``. Raises InvalidInputError outside [0.25, 4.00]."""
    if split_scale(base_id)[1] != 1.0:
        raise InvalidInputError(f"{base_id!r} is already a scaled instance; give its base id")
    text = f"{float(scale):.2f}"
    if not SCALE_RANGE[0] <= float(text) <= SCALE_RANGE[1]:
        raise InvalidInputError(f"scale {scale!r} of {base_id!r} must lie in [0.25, 4.00]")
    return base_id if text == "1.00" else f"{base_id}@{text}"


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

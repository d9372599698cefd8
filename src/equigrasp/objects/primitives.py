"""The ``primitives`` set: boxes, cylinders, spheres, capsules, tori and ellipsoids (4-20 cm).

Ids encode dimensions in millimetres; every primitive is centred at the origin with its axis
(cylinder, capsule, torus) along z:

- ``box_xXXX_yYYY_zZZZ``: side lengths.
- ``cylinder_rRRR_hHHH``: radius, height.
- ``sphere_rRRR``: radius.
- ``capsule_rRRR_hHHH``: radius, overall length (end to end, caps included).
- ``torus_rRRR_tTTT``: radius of the tube's centre circle, tube radius.
- ``ellipsoid_aAAA_bBBB_cCCC``: semi-axes along x, y, z.

Only trimesh is needed. Curved surfaces are tessellated finely (2-10k faces) so that the
polyhedral mesh is within about 0.1 mm of the ideal shape.
"""

from __future__ import annotations

import re

import numpy as np
import trimesh

from equigrasp.errors import UnknownNameError

PRIMITIVE_KEYS: tuple[str, ...] = (
    "box_x040_y040_z040",
    "box_x060_y060_z060",
    "box_x080_y080_z080",
    "box_x050_y030_z120",
    "box_x100_y060_z025",
    "box_x150_y040_z040",
    "box_x200_y050_z020",
    "cylinder_r020_h040",
    "cylinder_r020_h100",
    "cylinder_r030_h120",
    "cylinder_r040_h060",
    "cylinder_r015_h180",
    "cylinder_r050_h030",
    "sphere_r020",
    "sphere_r030",
    "sphere_r040",
    "sphere_r055",
    "capsule_r015_h080",
    "capsule_r020_h120",
    "capsule_r030_h160",
    "torus_r030_t012",
    "torus_r040_t010",
    "torus_r050_t015",
    "ellipsoid_a050_b030_c020",
    "ellipsoid_a040_b040_c025",
    "ellipsoid_a070_b035_c035",
)

_PATTERN = re.compile(r"^(box|cylinder|sphere|capsule|torus|ellipsoid)((?:_[a-z]\d{3})+)$")


def primitive_dimensions(key: str) -> tuple[str, dict[str, float]]:
    """``("cylinder", {"r": 0.03, "h": 0.12})`` from ``"cylinder_r030_h120"`` (metres)."""
    match = _PATTERN.match(key)
    if match is None or key not in PRIMITIVE_KEYS:
        raise UnknownNameError(
            f"unknown primitive {key!r}; the primitives set holds: {', '.join(PRIMITIVE_KEYS)}"
        )
    fields = {part[0]: int(part[1:]) / 1000.0 for part in match.group(2).strip("_").split("_")}
    return match.group(1), fields


def primitive_mesh(key: str) -> trimesh.Trimesh:
    """The closed mesh of primitive ``key`` in metres, centred at the origin."""
    kind, d = primitive_dimensions(key)
    if kind == "box":
        return trimesh.creation.box(extents=(d["x"], d["y"], d["z"]))
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=d["r"], height=d["h"], sections=96)
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=4, radius=d["r"])
    if kind == "capsule":
        return trimesh.creation.capsule(height=d["h"] - 2.0 * d["r"], radius=d["r"], count=[48, 48])
    if kind == "torus":
        return trimesh.creation.torus(d["r"], d["t"], major_sections=96, minor_sections=48)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    sphere.apply_scale((d["a"], d["b"], d["c"]))
    return sphere


def primitive_extents(key: str) -> np.ndarray:
    """(3,) ideal bounding-box side lengths of primitive ``key`` (m), without building a mesh."""
    kind, d = primitive_dimensions(key)
    if kind == "box":
        return np.array([d["x"], d["y"], d["z"]])
    if kind in ("cylinder", "capsule"):
        return np.array([2 * d["r"], 2 * d["r"], d["h"]])
    if kind == "sphere":
        return np.full(3, 2 * d["r"])
    if kind == "torus":
        outer = 2 * (d["r"] + d["t"])
        return np.array([outer, outer, 2 * d["t"]])
    return 2 * np.array([d["a"], d["b"], d["c"]])

"""The ``household`` set: 49 object_sim models (GRAB objects) from envpool-assets-mujoco-large.

Each folder ``object_sim/<name>/`` holds ``assets.xml`` (mesh files, optional mesh ``scale``)
and ``body.xml`` (geoms). The object mesh is the union of the visual mesh geoms (class other
than ``object_col``), placed by their geom ``pos`` / ``euler`` / ``quat`` (radians, MuJoCo's
intrinsic xyz Euler order) in the MuJoCo body frame, which is the object frame here. The
shipped convex collision parts are the ``object_col`` geoms, used as given for simulation
(each taken as its convex hull, as MuJoCo does). Decorative primitive geoms (clock face, caps,
bristles) are not part of the object mesh.

The STL files are in metres. Several visual meshes have small holes (seams, T-junction cracks);
they are capped with triangle fans (``close_holes=True``). ``coffeemug`` is a byte-identical
copy of ``mug`` and is left out, giving 49 objects (4-23.5 cm).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from lxml import etree

from equigrasp._assets import asset_path
from equigrasp.errors import UnknownNameError
from equigrasp.objects.model import ObjectModel
from equigrasp.objects.validate import repair_mesh

DISTRIBUTION = "envpool-assets-mujoco-large"
EXTRA = "household"
ROOT = "envpool_assets_mujoco_large/mujoco/myosuite/assets/myosuite/simhive/object_sim"

HOUSEHOLD_KEYS: tuple[str, ...] = (
    "airplane", "alarmclock", "apple", "banana", "binoculars", "bowl", "camera", "cubelarge",
    "cubemedium", "cubesmall", "cup", "cylinderlarge", "cylindermedium", "cylindersmall", "duck",
    "elephant", "eyeglasses", "flashlight", "flute", "gamecontroller", "hammer", "hand",
    "headphones", "knife", "lightbulb", "mouse", "mug", "phone", "piggybank", "pyramidlarge",
    "pyramidmedium", "pyramidsmall", "scissors", "spherelarge", "spheremedium", "spheresmall",
    "stamp", "stanfordbunny", "stapler", "teapot", "toothbrush", "toothpaste", "toruslarge",
    "torusmedium", "torussmall", "train", "watch", "waterbottle", "wineglass",
)  # fmt: skip


def household_root() -> Path:
    """The ``object_sim`` folder; raises MissingExtraError naming ``equigrasp[household]``."""
    return asset_path(DISTRIBUTION, ROOT, extra=EXTRA)


def load_household(key: str) -> ObjectModel:
    """The household object ``key`` (e.g. ``"apple"``) with its shipped convex parts."""
    folder = _folder(key)
    visual, collision = _geoms(folder)
    mesh = trimesh.util.concatenate([_placed_mesh(folder, g) for g in visual])
    mesh = repair_mesh(mesh, source=f"household/{key}", close_holes=True)
    parts = [_placed_mesh(folder, g).convex_hull for g in collision]
    return ObjectModel(f"household/{key}", mesh, shipped_parts=parts)


def household_extents(key: str) -> np.ndarray:
    """(3,) bounding-box extents (m) of the object mesh, from the visual meshes' vertices."""
    folder = _folder(key)
    visual, _ = _geoms(folder)
    points = np.vstack([_placed_mesh(folder, g).vertices for g in visual])
    return points.max(axis=0) - points.min(axis=0)


def _folder(key: str) -> Path:
    if key not in HOUSEHOLD_KEYS:
        raise UnknownNameError(
            f"unknown household object {key!r}; the household set holds: {', '.join(HOUSEHOLD_KEYS)}"
        )
    return household_root() / key


def _geoms(folder: Path) -> tuple[list[dict], list[dict]]:
    """Visual and collision mesh geoms of one object: dicts with file, scale, pos, rotation."""
    meshes = {}
    for element in etree.parse(str(folder / "assets.xml")).getroot().iter("mesh"):
        scale = np.array([float(s) for s in element.get("scale", "1 1 1").split()])
        meshes[element.get("name")] = (folder / Path(element.get("file")).name, scale)
    body = folder / "body.xml"
    visual, collision = [], []
    for geom in etree.parse(str(body if body.exists() else folder / "assets.xml")).getroot().iter("geom"):
        if geom.get("mesh") is None:
            continue  # decorative primitive
        file, scale = meshes[geom.get("mesh")]
        entry = {"file": file, "scale": scale, "pos": _vector(geom.get("pos"), 3), "rotation": _rotation(geom)}
        (collision if geom.get("class") == "object_col" else visual).append(entry)
    return visual, collision


def _placed_mesh(folder: Path, geom: dict) -> trimesh.Trimesh:
    mesh = trimesh.load(str(geom["file"]), force="mesh", process=False)
    vertices = (np.asarray(mesh.vertices) * geom["scale"]) @ geom["rotation"].T + geom["pos"]
    return trimesh.Trimesh(vertices=vertices, faces=np.asarray(mesh.faces), process=False)


def _vector(text: str | None, size: int) -> np.ndarray:
    return np.zeros(size) if text is None else np.array([float(x) for x in text.split()])


def _rotation(geom) -> np.ndarray:
    """R_body_geom from MuJoCo ``quat`` (w x y z) or ``euler`` (intrinsic x-y-z, radians)."""
    if geom.get("quat") is not None:
        w, x, y, z = _vector(geom.get("quat"), 4) / np.linalg.norm(_vector(geom.get("quat"), 4))
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])  # fmt: skip
    a, b, c = _vector(geom.get("euler"), 3)
    return _axis_rotation(0, a) @ _axis_rotation(1, b) @ _axis_rotation(2, c)


def _axis_rotation(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    rotation = np.eye(3)
    rotation[i, i], rotation[i, j], rotation[j, i], rotation[j, j] = c, -s, s, c
    return rotation

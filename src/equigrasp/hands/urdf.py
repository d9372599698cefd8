"""Load a hand from a URDF file into a :class:`mujoco.MjSpec`.

MuJoCo's URDF import keeps only collision geometry here: ``<visual>`` elements are taken out
before the import and added back as mesh geoms that do not collide (group 1), so every hand,
MJCF or URDF, has the same layout: visual meshes in groups 0-2, collision geoms with a
non-zero contype or conaffinity. ``package://`` paths are rewritten to absolute paths and
fixed joints are kept as bodies (``fusestatic="false"``) so links such as fingertips survive.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from lxml import etree
from scipy.spatial.transform import Rotation

from equigrasp.errors import InvalidInputError

_COMPILER = {"strippath": "false", "balanceinertia": "true", "boundmass": "1e-3",
             "boundinertia": "1e-7", "fusestatic": "false", "angle": "radian"}


def load_urdf_hand(path: Path, package_dirs: dict[str, Path]) -> mujoco.MjSpec:
    """A spec of the robot in ``path`` with ``package://NAME/`` resolved by ``package_dirs``.

    The URDF's root link becomes the single child body of the world at the identity pose.
    """
    root = etree.fromstring(_resolve_packages(path.read_text(), package_dirs).encode())
    visuals = _take_visuals(root)
    extension = etree.SubElement(root, "mujoco")
    etree.SubElement(extension, "compiler", **_COMPILER)
    spec = mujoco.MjSpec.from_string(etree.tostring(root).decode())
    spec.compiler.discardvisual = False  # URDF imports default to dropping non-colliding geoms
    for k, (link, mesh_file, scale, pos, quat) in enumerate(visuals):
        body = spec.body(link)
        mesh = spec.add_mesh(name=f"visual_{k}_{Path(mesh_file).stem}", file=mesh_file, scale=scale)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, pos=pos, quat=quat,
                      contype=0, conaffinity=0, group=1, density=0)
    return spec


def _resolve_packages(text: str, package_dirs: dict[str, Path]) -> str:
    for package, folder in package_dirs.items():
        text = text.replace(f"package://{package}/", f"{Path(folder).resolve()}/")
    if "package://" in text:
        raise InvalidInputError("URDF refers to a package:// path that no package folder resolves")
    return text


def _take_visuals(root: etree._Element) -> list[tuple[str, str, list[float], np.ndarray, np.ndarray]]:
    """Remove every ``<visual>`` with a mesh; return (link, file, scale, pos, wxyz quat)."""
    found = []
    for link in root.iter("link"):
        for visual in list(link.iter("visual")):
            mesh = visual.find("geometry/mesh")
            if mesh is not None:
                scale = [float(v) for v in mesh.get("scale", "1 1 1").split()]
                pos, quat = _origin(visual.find("origin"))
                found.append((link.get("name"), mesh.get("filename"), scale, pos, quat))
            link.remove(visual)
    return found


def _origin(origin: etree._Element | None) -> tuple[np.ndarray, np.ndarray]:
    """URDF ``<origin xyz rpy>`` as (position, wxyz quaternion); rpy is fixed-axis x-y-z."""
    xyz = np.zeros(3) if origin is None else np.array(origin.get("xyz", "0 0 0").split(), float)
    rpy = np.zeros(3) if origin is None else np.array(origin.get("rpy", "0 0 0").split(), float)
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    return xyz, np.array([w, x, y, z])

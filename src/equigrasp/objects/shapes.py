"""The ``shapes`` set: pybullet's procedurally generated objects ``random_urdfs/000..999``.

Each ``NNN.obj`` is a union of convex pieces (one OBJ object each) that touch face to face;
the URDF scales it (0.015 for every file). The object is built as follows:

1. vertices times the URDF collision-mesh scale;
2. **size rule**: with L the longest extent after step 1, the mesh is scaled uniformly by
   ``clip(L, 4 cm, 20 cm) / L``, so shapes already graspable keep the URDF size and the others
   move to the nearest bound (deterministic; no randomness);
3. each convex piece is grown by 0.1 % about its own vertex mean, so that touching pieces
   overlap, and the pieces are united (trimesh boolean, manifold3d engine); this removes the
   internal faces between pieces (7-27 % of the shipped faces' area) that would otherwise put
   surface samples and distance queries inside the solid. The surface moves outward by at most
   0.1 % of a piece's radius (< 0.1 mm);
4. the convex hulls of the scaled pieces (before growing) are the shipped collision parts.

Only the 977 files whose mesh trimesh reads as watertight are in the set
(:data:`EXCLUDED_KEYS` lists the others). Needs ``pip install 'equigrasp[shapes]'``
(pybullet for the files, manifold3d for the union).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import trimesh
from lxml import etree

from equigrasp._assets import asset_path
from equigrasp.errors import MissingExtraError, UnknownNameError
from equigrasp.objects.model import ObjectModel

DISTRIBUTION = "pybullet"
EXTRA = "shapes"
ROOT = "pybullet_data/random_urdfs"
SIZE_RANGE_M = (0.04, 0.20)
GROWTH = 1e-3

# not watertight as shipped (168 is empty)
EXCLUDED_KEYS: frozenset[str] = frozenset(
    f"{i:03d}"
    for i in (37, 99, 110, 121, 168, 230, 295, 302, 315, 384, 395, 429, 433, 439, 454, 523, 720, 741,
              782, 815, 824, 853, 922)
)  # fmt: skip
SHAPE_KEYS: tuple[str, ...] = tuple(f"{i:03d}" for i in range(1000) if f"{i:03d}" not in EXCLUDED_KEYS)


def shapes_root() -> Path:
    """The ``random_urdfs`` folder; raises MissingExtraError naming ``equigrasp[shapes]``."""
    return asset_path(DISTRIBUTION, ROOT, extra=EXTRA)


def load_shape(key: str) -> ObjectModel:
    """The shape ``key`` (e.g. ``"017"``), scaled by the size rule, pieces united."""
    _require_manifold()
    folder = _folder(key)
    raw = trimesh.load(str(folder / f"{key}.obj"), force="mesh")
    raw.apply_scale(urdf_scale(folder / f"{key}.urdf"))
    raw.apply_scale(graspable_factor(raw.extents))
    pieces = raw.split(only_watertight=False)
    grown = [_grown(piece) for piece in pieces]
    united = trimesh.boolean.union(grown, engine="manifold") if len(grown) > 1 else grown[0]
    parts = [piece.convex_hull for piece in pieces]
    return ObjectModel(f"shapes/{key}", united, shipped_parts=parts)


def shape_extents(key: str) -> np.ndarray:
    """(3,) extents (m) after the URDF scale and the size rule, read from the OBJ's vertex lines.

    The loaded object (pieces grown and united) is within 0.2 % of these.
    """
    folder = _folder(key)
    with open(folder / f"{key}.obj", "rb") as stream:
        lines = [line[2:] for line in stream if line.startswith(b"v ")]
    vertices = np.array([line.split()[:3] for line in lines], dtype=np.float64)
    vertices *= urdf_scale(folder / f"{key}.urdf")
    extents = vertices.max(axis=0) - vertices.min(axis=0)
    return extents * graspable_factor(extents)


def graspable_factor(extents: np.ndarray) -> float:
    """Uniform factor that brings the longest extent into [4 cm, 20 cm] (1 when already inside)."""
    longest = float(np.max(extents))
    return float(np.clip(longest, *SIZE_RANGE_M) / longest)


def urdf_scale(urdf: Path) -> np.ndarray:
    """(3,) scale of the URDF's collision mesh (1, 1, 1 when absent)."""
    mesh = etree.parse(str(urdf)).getroot().find(".//collision/geometry/mesh")
    text = mesh.get("scale") if mesh is not None else None
    return np.ones(3) if text is None else np.array([float(s) for s in text.split()])


def _grown(piece: trimesh.Trimesh) -> trimesh.Trimesh:
    centre = piece.vertices.mean(axis=0)
    vertices = centre + (piece.vertices - centre) * (1.0 + GROWTH)
    return trimesh.Trimesh(vertices=vertices, faces=piece.faces, process=False)


def _folder(key: str) -> Path:
    if key not in SHAPE_KEYS:
        reason = "is not watertight as shipped" if key in EXCLUDED_KEYS else "does not exist"
        raise UnknownNameError(
            f"shape {key!r} {reason}; the shapes set holds {len(SHAPE_KEYS)} ids '000'..'999' "
            f"except {', '.join(sorted(EXCLUDED_KEYS))} (list them: equigrasp objects --set shapes)"
        )
    return shapes_root() / key


def _require_manifold() -> None:
    if importlib.util.find_spec("manifold3d") is None:
        raise MissingExtraError(
            "the shapes set unites each shape's convex pieces with manifold3d, which is not installed; "
            "run: pip install 'equigrasp[shapes]'"
        )

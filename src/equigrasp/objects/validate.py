"""Reading, repairing and checking object meshes.

Every :class:`~equigrasp.objects.ObjectModel` holds a mesh that passed :func:`check_mesh`:
finite vertices, at least one non-degenerate face, watertight (every edge shared by exactly two
faces) with consistent outward winding, positive volume, and a longest extent between 1 cm and
2 m. :func:`repair_mesh` applies trimesh's standard repairs first; each failure raises
:class:`~equigrasp.errors.InvalidInputError` saying what is wrong and how to fix it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from equigrasp.errors import InvalidInputError

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
MIN_EXTENT_M = 0.01
MAX_EXTENT_M = 2.0
# a face is degenerate when its area is below this fraction of (longest extent)^2
DEGENERATE_AREA_FRACTION = 1e-10


def unit_scale(units: str) -> float:
    """Metres per file unit for ``units`` in ``{"m", "cm", "mm"}``."""
    if units not in UNIT_SCALE:
        raise InvalidInputError(
            f"units={units!r} is not supported; use one of {sorted(UNIT_SCALE)} (the unit the file is written in)"
        )
    return UNIT_SCALE[units]


def read_mesh_file(path: str | Path, *, units: str = "m") -> trimesh.Trimesh:
    """Read a triangle mesh file (OBJ, STL, PLY, GLB/GLTF, OFF) and scale it to metres.

    Scenes (GLB) are flattened with their node transforms applied. Nothing is repaired here.

    Raises:
        InvalidInputError: missing file, unsupported suffix, unreadable or corrupt content.
    """
    scale = unit_scale(units)
    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(f"mesh file {str(path)!r} does not exist; check the path")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InvalidInputError(
            f"mesh file {str(path)!r} has suffix {path.suffix!r}; supported: {', '.join(MESH_SUFFIXES)}"
        )
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on corrupt input
        raise InvalidInputError(
            f"cannot read mesh file {str(path)!r} ({type(exc).__name__}: {exc}); "
            "the file is corrupt or not a triangle mesh: re-export it as OBJ/STL/PLY/GLB"
        ) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise InvalidInputError(
            f"mesh file {str(path)!r} holds no triangles ({type(loaded).__name__}); "
            "export the object as a triangle mesh"
        )
    if scale != 1.0 and len(loaded.vertices):
        loaded.apply_scale(scale)
    return loaded


def repair_mesh(mesh: trimesh.Trimesh, *, source: str, close_holes: bool = False) -> trimesh.Trimesh:
    """A repaired copy of ``mesh``; the input is left untouched.

    Steps: merge coincident vertices; drop faces with a repeated vertex; drop duplicated faces
    and back-to-back face pairs (zero-volume flaps); ``trimesh.repair.fill_holes`` (triangle and
    quad holes; with ``close_holes`` every boundary loop is capped by a fan); fix the winding so
    normals point outwards (``trimesh.repair.fix_normals``).

    Raises:
        InvalidInputError: empty mesh, non-finite vertices, or nothing left after dropping
            degenerate and cancelling faces (these cannot be repaired).
    """
    _check_not_empty(mesh, source)
    _check_finite(mesh, source)
    out = trimesh.Trimesh(
        vertices=np.asarray(mesh.vertices, dtype=np.float64).copy(),
        faces=np.asarray(mesh.faces, dtype=np.int64).copy(),
        process=False,
    )
    out.merge_vertices()
    keep = _faces_kept(out.faces)
    if not keep.any():
        raise InvalidInputError(
            f"mesh {source!r} is degenerate: all {len(keep)} faces have repeated vertices or cancel in "
            "back-to-back pairs, so it encloses no volume (a flat or zero-thickness model); "
            "give the object thickness before using it"
        )
    out.update_faces(keep)
    out.remove_unreferenced_vertices()
    if len(out.faces) and not out.is_watertight:
        trimesh.repair.fill_holes(out)
    if len(out.faces):
        trimesh.repair.fix_normals(out, multibody=True)
    if close_holes and len(out.faces) and len(_open_half_edges(out.faces)):
        out = _cap_holes(out)
    return out


def is_closed(faces: np.ndarray) -> bool:
    """True when every edge is used equally often in both directions (no hole, consistent winding).

    This is trimesh's ``is_watertight and is_winding_consistent`` extended to edges shared by
    four or six faces (bodies touching along an edge), for which inside/outside is still defined.
    """
    return len(faces) > 0 and len(_open_half_edges(faces)) == 0


def _open_half_edges(faces: np.ndarray) -> np.ndarray:
    """(K, 2) directed edges (as wound in their faces) left unmatched by a reverse edge."""
    half = np.asarray(faces, dtype=np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = np.sort(half, axis=1)
    forward = half[:, 0] < half[:, 1]
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    balance = np.bincount(inverse, weights=np.where(forward, 1.0, -1.0)).round().astype(np.int64)
    surplus = balance[inverse]
    # a half-edge is open when it belongs to the surplus direction; keep |surplus| of them per edge
    candidate = np.flatnonzero(np.where(forward, surplus > 0, surplus < 0))
    order = candidate[np.argsort(inverse[candidate], kind="stable")]
    groups = inverse[order]
    rank = np.arange(len(order)) - np.searchsorted(groups, groups, side="left")
    return half[order[rank < np.abs(surplus[order])]]


def _cap_holes(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Close every hole with a fan of triangles around the centroid of its boundary vertices."""
    open_edges = _open_half_edges(mesh.faces)
    n = len(mesh.vertices)
    graph = coo_matrix((np.ones(len(open_edges)), (open_edges[:, 0], open_edges[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    holes, hole_of_edge = np.unique(label[open_edges[:, 0]], return_inverse=True)
    centres = np.zeros((len(holes), 3))
    boundary_vertices = np.unique(open_edges)
    hole_of_vertex = np.searchsorted(holes, label[boundary_vertices])
    np.add.at(centres, hole_of_vertex, mesh.vertices[boundary_vertices])
    centres /= np.bincount(hole_of_vertex, minlength=len(holes))[:, None]
    caps = np.column_stack([open_edges[:, 1], open_edges[:, 0], n + hole_of_edge.reshape(-1)])
    return trimesh.Trimesh(
        vertices=np.vstack([mesh.vertices, centres]), faces=np.vstack([mesh.faces, caps]), process=False
    )


def check_mesh(mesh: trimesh.Trimesh, *, source: str, units: str | None = None) -> None:
    """Raise :class:`InvalidInputError` unless ``mesh`` is a usable object mesh in metres.

    Args:
        mesh: the candidate mesh, vertices in metres.
        source: file name or object id, quoted in messages.
        units: the unit the caller read the file in (for the unit hint), None for in-memory meshes.
    """
    _check_not_empty(mesh, source)
    _check_finite(mesh, source)
    longest = float(np.max(mesh.extents))
    areas = np.asarray(mesh.area_faces)
    if longest <= 0.0 or not np.any(areas > DEGENERATE_AREA_FRACTION * longest**2):
        raise InvalidInputError(
            f"mesh {source!r} is degenerate: all {len(mesh.faces)} faces have zero area; "
            "the file holds no solid: export the object's surface, not its edges or points"
        )
    if float(np.min(mesh.extents)) <= 1e-9 * longest:
        raise InvalidInputError(
            f"mesh {source!r} is degenerate: it is flat (extents {_fmt_extents(mesh.extents)}), so it has zero "
            "volume; give the object thickness (e.g. Blender 'Solidify') before using it"
        )
    if not is_closed(mesh.faces):
        raise InvalidInputError(_not_watertight_message(mesh, source))
    if not float(mesh.volume) > 1e-9 * longest**3:
        raise InvalidInputError(
            f"mesh {source!r} is degenerate: volume {float(mesh.volume):.3g} m^3 for extents "
            f"{_fmt_extents(mesh.extents)}; flip inverted faces or remove the inner shell"
        )
    _check_size(longest, source, units)


def _faces_kept(faces: np.ndarray) -> np.ndarray:
    """Mask of faces to keep: no repeated vertex, no duplicate, no back-to-back pair.

    Faces over the same three vertices cancel in pairs of opposite orientation; of the surplus
    orientation (if any) the first face is kept.
    """
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    order = np.argsort(faces, axis=1)
    even = (order[:, 1] - order[:, 0]) % 3 == 1  # sorted order is a rotation of the face's order
    _, group = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True)
    group = group.reshape(-1)
    valid = ~repeated
    n_groups = int(group.max()) + 1 if len(group) else 0
    n_even = np.bincount(group[valid & even], minlength=n_groups)
    n_odd = np.bincount(group[valid & ~even], minlength=n_groups)
    surplus_even = n_even > n_odd
    wanted = valid & (n_even != n_odd)[group] & (even == surplus_even[group])
    keep = np.zeros(len(faces), dtype=bool)
    candidates = np.flatnonzero(wanted)
    _, first = np.unique(group[candidates], return_index=True)
    keep[candidates[first]] = True
    return keep


def _check_not_empty(mesh: trimesh.Trimesh, source: str) -> None:
    if not isinstance(mesh, trimesh.Trimesh):
        raise InvalidInputError(
            f"object {source!r} must be a trimesh.Trimesh, got {type(mesh).__name__}; "
            "use trimesh.load(path, force='mesh') or ObjectModel.from_file"
        )
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise InvalidInputError(
            f"mesh {source!r} is empty ({len(mesh.vertices)} vertices, {len(mesh.faces)} faces); "
            "check the file exports triangles (not only points or lines)"
        )


def _check_finite(mesh: trimesh.Trimesh, source: str) -> None:
    bad = ~np.isfinite(np.asarray(mesh.vertices)).all(axis=1)
    if bad.any():
        raise InvalidInputError(
            f"mesh {source!r} has {int(bad.sum())} vertices with NaN or infinite coordinates "
            f"(first at index {int(np.flatnonzero(bad)[0])}); remove or fix them in the exporter"
        )


def _not_watertight_message(mesh: trimesh.Trimesh, source: str) -> str:
    counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)[1]
    boundary = int(np.sum(counts == 1))
    unmatched = len(_open_half_edges(mesh.faces)) - boundary
    what = []
    if boundary:
        what.append(f"{boundary} boundary edges (holes)")
    if unmatched > 0:
        what.append(f"{unmatched} edges whose faces disagree in winding")
    return (
        f"mesh {source!r} is not watertight after repair (merge vertices, fill_holes, fix_normals): "
        f"{', '.join(what) or 'open surface'}. Close it in a mesh editor (MeshLab 'Close Holes', "
        "Blender '3D-Print Toolbox > Make Manifold'), or pass close_holes=True to cap every hole "
        "with a fan of triangles (right for small, nearly flat holes)"
    )


def _check_size(longest: float, source: str, units: str | None) -> None:
    if MIN_EXTENT_M <= longest <= MAX_EXTENT_M:
        return
    problem = "larger than 2 m" if longest > MAX_EXTENT_M else "smaller than 1 cm"
    raise InvalidInputError(
        f"object {source!r} has longest extent {longest:.4g} m, {problem}: "
        f"graspable objects are 1 cm to 2 m. {_unit_hint(longest, units)}"
    )


def _unit_hint(longest: float, units: str | None) -> str:
    """The unit that brings ``longest`` (metres, read with ``units``) nearest to 10 cm."""
    current = UNIT_SCALE.get(units or "m", 1.0)
    raw = longest / current
    plausible = {u: raw * s for u, s in UNIT_SCALE.items() if MIN_EXTENT_M <= raw * s <= MAX_EXTENT_M}
    if not plausible:
        return "Check the file's units and scale the mesh into that range."
    best = min(plausible, key=lambda u: abs(np.log(plausible[u] / 0.1)))
    if units is None:
        return (
            f"The mesh is probably in {best}: scale it with mesh.apply_scale({UNIT_SCALE[best]:g}) "
            f'(or read the file with units="{best}").'
        )
    return (
        f'The file is probably in {best}, not {units}: pass units="{best}" '
        f"(CLI: --units {best}), which gives {plausible[best]:.3g} m."
    )


def _fmt_extents(extents: np.ndarray) -> str:
    return "(" + ", ".join(f"{float(e):.4g}" for e in extents) + ") m"

"""ObjectModel: a named, closed object mesh in metres with surface sampling and SDF queries.

An object is expressed in its own mesh frame (the frame of the file or of the built-in set);
nothing is recentred unless :meth:`ObjectModel.centred` is called, which returns a new object.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import trimesh

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import require_generator
from equigrasp.objects.decompose import DecompositionParams, coacd_parts
from equigrasp.objects.sdf import ClosestPointFn, MeshSDF, SignedDistanceFn
from equigrasp.objects.validate import check_mesh, read_mesh_file, repair_mesh


class ObjectModel:
    """A graspable object: stable id ``name`` and a closed triangle mesh in metres.

    Build one with :meth:`from_file`, :meth:`from_trimesh` or
    :func:`equigrasp.objects.load_object`. The constructor checks the mesh (closed, finite,
    positive volume, longest extent 1 cm - 2 m) but does not repair it.

    Args:
        name: stable id, e.g. ``"primitives/cylinder_r030_h120"`` or ``"household/apple"``.
        mesh: closed mesh in metres, in the object frame. It is copied.
        shipped_parts: convex collision parts shipped with the model (object frame), if any.
        units: the unit the mesh was read in (only used to phrase the size error).
    """

    def __init__(
        self,
        name: str,
        mesh: trimesh.Trimesh,
        *,
        shipped_parts: Sequence[trimesh.Trimesh] | None = None,
        units: str | None = None,
    ) -> None:
        if not isinstance(name, str) or not name.strip():
            raise InvalidInputError(f"object name must be a non-empty string, got {name!r}")
        check_mesh(mesh, source=name, units=units)
        self._name = name
        self._mesh = trimesh.Trimesh(
            vertices=np.array(mesh.vertices, dtype=np.float64), faces=np.array(mesh.faces, dtype=np.int64),
            process=False,
        )
        self._shipped_parts = None if shipped_parts is None else [p.copy() for p in shipped_parts]
        self._sdf: MeshSDF | None = None

    @classmethod
    def from_trimesh(
        cls, mesh: trimesh.Trimesh, name: str, *, repair: bool = True, close_holes: bool = False
    ) -> ObjectModel:
        """An object from an in-memory mesh already in metres (repaired first unless ``repair=False``)."""
        if repair:
            mesh = repair_mesh(mesh, source=name, close_holes=close_holes)
        return cls(name, mesh)

    @classmethod
    def from_file(
        cls,
        path: str | Path,
        *,
        units: str = "m",
        name: str | None = None,
        repair: bool = True,
        close_holes: bool = False,
    ) -> ObjectModel:
        """An object from an OBJ / STL / PLY / GLB file.

        Args:
            path: the mesh file.
            units: unit of the file's coordinates: ``"m"``, ``"cm"`` or ``"mm"``.
            name: object id; defaults to ``"file/<stem>"``.
            repair: merge vertices, drop duplicate faces, fill triangle/quad holes, fix winding.
            close_holes: also cap every remaining hole with a fan of triangles.
        """
        mesh = read_mesh_file(path, units=units)
        name = name if name is not None else f"file/{Path(path).stem}"
        if repair:
            mesh = repair_mesh(mesh, source=str(path), close_holes=close_holes)
        return cls(name, mesh, units=units)

    # ---------------------------------------------------------------- properties

    @property
    def name(self) -> str:
        """Stable string id."""
        return self._name

    @property
    def mesh(self) -> trimesh.Trimesh:
        """The closed mesh in metres, object frame. Treat as read-only (SDF caches depend on it)."""
        return self._mesh

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned min and max corners in the object frame (m)."""
        return np.array(self._mesh.bounds)

    @property
    def extents(self) -> np.ndarray:
        """(3,) axis-aligned bounding-box side lengths in the object frame (m)."""
        return np.array(self._mesh.extents)

    @property
    def size(self) -> float:
        """Longest axis-aligned extent (m)."""
        return float(np.max(self._mesh.extents))

    @property
    def volume(self) -> float:
        """Enclosed volume (m^3)."""
        return float(self._mesh.volume)

    @property
    def centroid(self) -> np.ndarray:
        """(3,) centre of the enclosed volume (uniform density) in the object frame (m)."""
        return np.array(self._mesh.center_mass)

    def __repr__(self) -> str:
        ext = ", ".join(f"{e * 100:.1f}" for e in self.extents)
        return f"ObjectModel({self._name!r}, extents=({ext}) cm, faces={len(self._mesh.faces)})"

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_sdf"] = None  # the AABB tree is rebuilt on first query after unpickling
        return state

    # ---------------------------------------------------------------- derived objects

    def centred(self) -> ObjectModel:
        """A new object whose frame origin is this object's volume centroid (axes unchanged).

        Points map as ``p_centred = p_original - centroid``; the new name is ``name + ":centred"``.
        """
        moved = self._mesh.copy()
        moved.apply_translation(-self.centroid)
        parts = None
        if self._shipped_parts is not None:
            parts = [p.copy().apply_translation(-self.centroid) for p in self._shipped_parts]
        return ObjectModel(f"{self._name}:centred", moved, shipped_parts=parts)

    def scaled(self, factor: float, *, name: str | None = None) -> ObjectModel:
        """A new object scaled by ``factor`` about the object frame origin: ``p_scaled = factor * p``.

        Its convex parts are this object's :meth:`convex_parts` (shipped, the mesh itself, or
        CoACD from the disk cache) scaled the same way, given to it as shipped parts: no new
        decomposition runs, and the judge collides the scaled object with the scaled geometry of
        the base. The new name is ``name`` (default ``f"{self.name}@{factor:.2f}"``).
        """
        if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not np.isfinite(factor) or factor <= 0:
            raise InvalidInputError(f"scale factor must be a finite number > 0, got {factor!r}")
        mesh = self._mesh.copy()
        mesh.apply_scale(float(factor))
        parts = [p.copy().apply_scale(float(factor)) for p in self.convex_parts()]
        return ObjectModel(name if name is not None else f"{self._name}@{factor:.2f}", mesh, shipped_parts=parts)

    # ---------------------------------------------------------------- sampling

    def sample_surface(
        self, n: int, *, generator: torch.Generator, dtype: torch.dtype = torch.float32
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Area-uniform surface samples with outward unit normals.

        Faces are drawn with probability proportional to their area and points uniformly inside
        each face (square-root barycentric warp); normals are the face normals.

        Args:
            n: number of points (>= 1).
            generator: torch generator (required; no global RNG); the same generator state
                gives the same points. The draws are made on its device; the result is on the CPU.

        Returns:
            points: (n, 3) in the object frame (m); normals: (n, 3) unit, outward.
        """
        if not isinstance(n, int) or n < 1:
            raise InvalidInputError(f"n must be a positive integer, got {n!r}")
        require_generator(generator, "ObjectModel.sample_surface")
        vertices = torch.from_numpy(np.array(self._mesh.vertices))
        faces = torch.from_numpy(np.array(self._mesh.faces))
        areas = torch.from_numpy(np.array(self._mesh.area_faces))
        normals = torch.from_numpy(np.array(self._mesh.face_normals))
        here = generator.device
        chosen = torch.multinomial(areas.to(here), n, replacement=True, generator=generator).cpu()
        r = torch.rand(n, 2, generator=generator, dtype=torch.float64, device=here).cpu()
        s = torch.sqrt(r[:, :1])
        weights = torch.cat([1.0 - s, s * (1.0 - r[:, 1:]), s * r[:, 1:]], dim=1)  # (n, 3)
        corners = vertices[faces[chosen]]  # (n, 3, 3)
        points = (weights[:, :, None] * corners).sum(dim=1)
        return points.to(dtype), normals[chosen].to(dtype)

    # ---------------------------------------------------------------- distance queries

    @property
    def sdf(self) -> MeshSDF:
        """The distance accelerator (AABB tree), built on first use."""
        if self._sdf is None:
            self._sdf = MeshSDF(self._mesh.vertices, self._mesh.faces)
        return self._sdf

    def signed_distance(self, points: torch.Tensor) -> torch.Tensor:
        """Exact signed distance to the surface, negative inside; differentiable in ``points``.

        Args:
            points: (..., 3) float tensor in the object frame (m).

        Returns:
            (...) signed distance (m), same dtype and device as ``points``. The gradient is the
            unit direction from the closest surface point (times the sign), i.e. the true SDF
            gradient; on the surface it is the outward (pseudo)normal. Computed in float64 on
            the CPU (libigl AABB tree); see :mod:`equigrasp.objects.sdf` for how the sign is found.
        """
        return SignedDistanceFn.apply(points, self.sdf)

    def closest_points(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Closest surface point and outward normal for each query point.

        Args:
            points: (..., 3) float tensor in the object frame (m).

        Returns:
            closest: (..., 3) on the surface, differentiable in ``points`` (tangent projection).
            normal: (..., 3) unit outward normal at the closest point as seen from the query:
            the SDF gradient ``sign * (q - c) / |q - c|``, which is the face normal wherever the
            closest point lies inside a face, and the pseudonormal for points on the surface.
            Not differentiable.
        """
        return ClosestPointFn.apply(points, self.sdf)

    # ---------------------------------------------------------------- simulation geometry

    def convex_parts(self, params: DecompositionParams | None = None) -> list[trimesh.Trimesh]:
        """Convex meshes (object frame, metres) whose union approximates the object, for simulation.

        Shipped parts where the set provides them (household), the mesh itself when it is convex
        (box, sphere, cylinder, capsule, ellipsoid), otherwise CoACD with ``params``, cached on
        disk (see :mod:`equigrasp.objects.decompose`).
        """
        if self._shipped_parts is not None:
            return [p.copy() for p in self._shipped_parts]
        if self._mesh.is_convex:
            return [self._mesh.copy()]
        return coacd_parts(self._mesh, params)

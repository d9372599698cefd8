"""Collision primitives of a hand, read from the compiled model's collision geoms.

Collision geoms are those with a non-zero contype or conaffinity. Spheres, capsules, boxes,
cylinders and ellipsoids are taken as they are (MuJoCo size conventions: capsule and cylinder
``(radius, half_length)`` along local z, box half extents). A mesh geom (MuJoCo collides with
its convex hull) is replaced by the smaller-volume of two primitives that enclose all its
vertices: the oriented bounding box, or a capsule along the vertices' principal axis (a
sphere if that capsule has no length). The
hand-side signed distance of a point is the minimum over primitives (negative inside), and the
simulation model collides with these same primitives (:mod:`equigrasp.hands.sim`).

Also here: :func:`union_distance` and :func:`project_onto_union`, which put contact
candidates onto the surface of a link's primitives (:mod:`equigrasp.hands.points`).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch
import trimesh

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.primitives import primitive_sdf
from equigrasp.hands.meshes import geom_transform, mesh_of_geom

KINDS = ("sphere", "capsule", "box", "cylinder", "ellipsoid")
_KIND_OF_GEOM = {int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
                 int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
                 int(mujoco.mjtGeom.mjGEOM_BOX): "box",
                 int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
                 int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}
GEOM_TYPE = {kind: mujoco.mjtGeom(code) for code, kind in _KIND_OF_GEOM.items()}
"""Primitive kind -> MuJoCo geom type."""


@dataclass(frozen=True)
class Primitive:
    """One collision primitive.

    Args:
        link: index into the hand's link names.
        kind: one of :data:`KINDS`.
        size: (3,) MuJoCo geom size (unused entries 0).
        T_link_primitive: (4, 4) pose of the primitive in its link frame.
        source: the geom's name (or ``"geom <id>"``), with ``" (fitted to mesh)"`` if fitted.
        geom: id of that geom in the hand's compiled model (:attr:`HandModel.mj_model`).
    """

    link: int
    kind: str
    size: np.ndarray
    T_link_primitive: np.ndarray
    source: str
    geom: int


def bounding_radius(kind: str, size: np.ndarray) -> float:
    """Radius of the smallest ball about the primitive's origin that holds it (MuJoCo sizes)."""
    r, h = float(size[0]), float(size[1])
    radius = {"sphere": r, "capsule": r + h, "cylinder": float(np.hypot(r, h)),
              "box": float(np.linalg.norm(size[:3])), "ellipsoid": float(np.max(size[:3]))}
    if kind not in radius:
        raise InvalidInputError(f"unknown primitive kind {kind!r}; known: {', '.join(KINDS)}")
    return radius[kind]


def collision_primitives(model: mujoco.MjModel, link_of_body: dict[int, int]) -> list[Primitive]:
    """Primitives of every collision geom on the given bodies, in geom order."""
    found = []
    for g in range(model.ngeom):
        body = int(model.geom_bodyid[g])
        if body not in link_of_body or not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        name = model.geom(g).name or f"geom {g}"
        kind = _KIND_OF_GEOM.get(int(model.geom_type[g]))
        if kind is not None:
            size = np.array(model.geom_size[g], dtype=np.float64)
            found.append(Primitive(link_of_body[body], kind, size, geom_transform(model, g), name, g))
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            kind, size, T = fit_primitive(mesh_of_geom(model, g).vertices)
            found.append(Primitive(link_of_body[body], kind, size, T, f"{name} (fitted to mesh)", g))
        else:
            raise InvalidInputError(f"collision geom {name!r}: type {model.geom_type[g]} is not supported")
    return found


def fit_primitive(vertices: np.ndarray) -> tuple[str, np.ndarray, np.ndarray]:
    """Smaller-volume enclosing box or capsule of ``vertices`` (V, 3): (kind, size, T_frame_primitive)."""
    box_T, half = _oriented_box(vertices)
    cap_T, radius, half_length = _principal_capsule(vertices)
    box_volume = 8.0 * float(np.prod(half))
    capsule_volume = np.pi * radius**2 * (2.0 * half_length + 4.0 / 3.0 * radius)
    if capsule_volume < box_volume:
        if half_length < 1e-6:
            return "sphere", np.array([radius, 0.0, 0.0]), cap_T
        return "capsule", np.array([radius, half_length, 0.0]), cap_T
    return "box", half, box_T


def _oriented_box(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    to_origin, extents = trimesh.bounds.oriented_bounds(vertices)
    return np.linalg.inv(to_origin), np.asarray(extents, dtype=np.float64) / 2.0


def _principal_capsule(vertices: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Capsule along the principal axis enclosing every vertex; returns (T, radius, half_length)."""
    centre = vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(vertices - centre, full_matrices=False)
    axes = np.stack([vt[1], vt[2], vt[0]], axis=1)  # columns x, y, z with z the principal axis
    if np.linalg.det(axes) < 0:
        axes[:, 0] *= -1.0
    local = (vertices - centre) @ axes
    mid_xy = (local[:, :2].min(axis=0) + local[:, :2].max(axis=0)) / 2.0
    rho = np.linalg.norm(local[:, :2] - mid_xy, axis=1)
    radius = float(rho.max())
    reach = np.sqrt(np.maximum(radius**2 - rho**2, 0.0))  # axial slack of each vertex
    top, bottom = float((local[:, 2] - reach).max()), float((local[:, 2] + reach).min())
    half_length = max((top - bottom) / 2.0, 0.0)
    T = np.eye(4)
    T[:3, :3] = axes
    T[:3, 3] = centre + axes @ np.array([mid_xy[0], mid_xy[1], (top + bottom) / 2.0])
    return T, radius, half_length


def self_collision_pairs(parent: list[int], has_primitive: list[bool],
                         excluded: set[frozenset[int]]) -> list[tuple[int, int]]:
    """Link pairs (i < j) that may collide: both carry primitives and are not adjacent.

    Adjacency skips links without primitives (a knuckle between palm and proximal makes the
    two adjacent). ``excluded`` holds further pairs to leave out.
    """
    def carrier_parent(link: int) -> int:
        p = parent[link]
        while p >= 0 and not has_primitive[p]:
            p = parent[p]
        return p

    carriers = [i for i, h in enumerate(has_primitive) if h]
    adjacent = {frozenset((i, carrier_parent(i))) for i in carriers}
    return [(i, j) for a, i in enumerate(carriers) for j in carriers[a + 1:]
            if frozenset((i, j)) not in adjacent and frozenset((i, j)) not in excluded]


def primitive_mesh(kind: str, size: np.ndarray) -> trimesh.Trimesh:
    """Triangle mesh of a primitive in its own frame (MuJoCo size conventions)."""
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=float(size[0]))
    if kind == "capsule":
        return trimesh.creation.capsule(height=2.0 * float(size[1]), radius=float(size[0]), count=[24, 24])
    if kind == "box":
        return trimesh.creation.box(extents=2.0 * np.asarray(size[:3], float))
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=float(size[0]), height=2.0 * float(size[1]), sections=48)
    if kind == "ellipsoid":
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        mesh.apply_scale(np.asarray(size[:3], float))
        return mesh
    raise InvalidInputError(f"unknown primitive kind {kind!r}; known: {', '.join(KINDS)}")


def primitive_surface_samples(primitives: tuple[Primitive, ...], T_frame_primitive,
                              per_primitive: int = 256, seed: int = 0):
    """Points on every primitive's surface in the frame of ``T_frame_primitive`` (G, 4, 4).

    Returns:
        points (N, 3) as a tensor like ``T_frame_primitive``, and the link (N,) of each point.
    """
    pts, links = [], []
    for k, p in enumerate(primitives):
        local, _ = trimesh.sample.sample_surface(primitive_mesh(p.kind, p.size), per_primitive, seed=seed + k)
        T = T_frame_primitive[k]
        local = torch.as_tensor(np.asarray(local), dtype=T.dtype, device=T.device)
        pts.append(local @ T[:3, :3].T + T[:3, 3])
        links += [p.link] * per_primitive
    return torch.cat(pts), torch.tensor(links)


def union_distance(primitives, T_frame_primitive, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) to the union of ``primitives`` and its gradient (N, 3), float64.

    Args:
        primitives: the primitives (kind and size are used).
        T_frame_primitive: (4, 4) pose of each primitive in the frame of ``points``.
        points: (N, 3).
    """
    x = torch.tensor(np.asarray(points, dtype=np.float64)).requires_grad_(True)
    T = torch.as_tensor(np.asarray(T_frame_primitive, dtype=np.float64)).reshape(-1, 4, 4)
    d = torch.full((len(x),), float("inf"), dtype=torch.float64)
    for kind in KINDS:  # one batched evaluation per kind
        idx = [k for k, p in enumerate(primitives) if p.kind == kind]
        if idx:
            size = torch.tensor(np.stack([primitives[k].size for k in idx]))
            local = (x - T[idx, None, :3, 3]) @ T[idx, :3, :3]  # (G, N, 3)
            d = torch.minimum(d, primitive_sdf(kind, size, local).min(dim=0).values)
    (grad,) = torch.autograd.grad(d.sum(), x)
    return d.detach().numpy(), grad.numpy()


def project_onto_union(primitives, T_frame_primitive, points: np.ndarray,
                       steps: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move ``points`` (N, 3) onto the surface of the union of ``primitives`` by Newton steps
    ``p <- p - d(p) grad d(p)`` (exact in one step for a point outside one primitive; points
    inside overlapping primitives step out of each in turn).

    Returns:
        points (N, 3), outward unit normals = grad d there (N, 3), and the remaining signed
        distance (N,) (about 0 where converged).
    """
    points = np.array(points, dtype=np.float64)
    active = np.arange(len(points))
    for _ in range(steps):
        d, grad = union_distance(primitives, T_frame_primitive, points[active])
        moving = np.abs(d) > 1e-12
        active = active[moving]
        if active.size == 0:
            break
        points[active] -= d[moving, None] * grad[moving]
    d, grad = union_distance(primitives, T_frame_primitive, points)
    return points, grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-300), d

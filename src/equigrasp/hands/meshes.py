"""Visual meshes of a hand's links and the points sampled on them once, at build time.

Visual meshes are the mesh geoms in MuJoCo's default-visible groups 0-2 (collision-only
geoms sit in groups 3-4 in the hands used here). Points and normals are in link frames.
Sampling is deterministic: a fixed-seed area-uniform sample, of which only exposed points
are kept (the ray along the outward normal does not hit the link's mesh again: CAD meshes of
these hands contain hollow shells and internal parts, 20-60 % of their area), thinned by
farthest-point sampling so the kept points spread evenly.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch
import trimesh

from equigrasp.geometry.pointcloud import farthest_point_sampling

VISUAL_GROUPS = (0, 1, 2)
_RAY_OFFSET = 1e-5  # start occlusion rays 10 um outside the surface


@dataclass(frozen=True)
class LinkSamples:
    """A dense, fixed-seed surface sample of one link: points (S, 3) and unit normals (S, 3)."""

    link: int
    area: float
    points: np.ndarray
    normals: np.ndarray


def geom_transform(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """T_link_geom (4, 4) of a compiled geom."""
    T = np.eye(4)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, model.geom_quat[geom])
    T[:3, :3] = mat.reshape(3, 3)
    T[:3, 3] = model.geom_pos[geom]
    return T


def mesh_of_geom(model: mujoco.MjModel, geom: int) -> trimesh.Trimesh:
    """The geom's mesh (as compiled by MuJoCo) in the frame of its body."""
    mesh_id = int(model.geom_dataid[geom])
    v0, nv = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
    f0, nf = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
    vertices = np.asarray(model.mesh_vert[v0:v0 + nv], dtype=np.float64)
    faces = np.asarray(model.mesh_face[f0:f0 + nf], dtype=np.int64)
    T = geom_transform(model, geom)
    return trimesh.Trimesh(vertices @ T[:3, :3].T + T[:3, 3], faces, process=False)


def visual_geoms(model: mujoco.MjModel, body: int) -> list[int]:
    """Ids of the visual mesh geoms of ``body``."""
    return [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) == body
            and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and model.geom_group[g] in VISUAL_GROUPS]


def visual_meshes(model: mujoco.MjModel, links: list[int]) -> dict[int, trimesh.Trimesh]:
    """Body id -> its visual mesh (all visual mesh geoms of the body, concatenated)."""
    meshes = {}
    for body in links:
        parts = [mesh_of_geom(model, g) for g in visual_geoms(model, body)]
        if parts:
            meshes[body] = trimesh.util.concatenate(parts)
    return meshes


def exposed(model: mujoco.MjModel, data: mujoco.MjData, body: int, points: np.ndarray,
            normals: np.ndarray) -> np.ndarray:
    """(S,) True where the ray from a link-frame point along its normal leaves the link's visual
    mesh without hitting it again: outer surface, not an inner wall of a hollow part.

    ``data`` must hold the kinematics (``mj_kinematics``) of ``model``.
    """
    R, t = data.xmat[body].reshape(3, 3), data.xpos[body]
    origins = (points + _RAY_OFFSET * normals) @ R.T + t
    directions = normals @ R.T
    geoms = visual_geoms(model, body)
    keep = np.ones(len(points), dtype=bool)
    for i, (p, v) in enumerate(zip(origins, directions)):
        keep[i] = all(mujoco.mj_rayMesh(model, data, g, p, v) < 0 for g in geoms)
    return keep


def dense_samples(link: int, mesh: trimesh.Trimesh, count: int, seed: int) -> LinkSamples:
    """``count`` area-uniform points on ``mesh`` with outward face normals (fixed seed)."""
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
    normals = np.asarray(mesh.face_normals[faces], dtype=np.float64)
    normals *= _outward_sign(mesh) / np.linalg.norm(normals, axis=1, keepdims=True)
    return LinkSamples(link, float(mesh.area), np.asarray(points, dtype=np.float64), normals)


def _outward_sign(mesh: trimesh.Trimesh) -> float:
    """+1 if face normals point away from the mesh's interior on (area-weighted) average."""
    centre = mesh.vertices.mean(axis=0)
    outward = np.einsum("ij,ij->i", mesh.triangles_center - centre, mesh.face_normals)
    return 1.0 if float((outward * mesh.area_faces).sum()) >= 0 else -1.0


def thin(samples: LinkSamples, count: int, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``count`` evenly spread points (and normals) of ``samples``, optionally of ``mask`` only."""
    points, normals = samples.points, samples.normals
    if mask is not None:
        points, normals = points[mask], normals[mask]
    keep = farthest_point_sampling(torch.from_numpy(points), min(count, len(points))).numpy()
    return points[keep], normals[keep]

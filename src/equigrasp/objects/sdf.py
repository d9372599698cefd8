"""Exact signed distance and closest points to a closed triangle mesh, batched, differentiable.

Distances come from libigl's AABB tree (built once per mesh, exact point-triangle distance;
zero-area faces are left out, which changes no distance on a closed mesh). The sign is taken
from the angle-weighted pseudonormal of the closest feature -- face, edge or vertex (Baerentzen
& Aanaes 2005) -- which is exact where the surface around the closest point is a clean,
consistently wound sheet with the solid behind it. At build time every face is probed: the
generalised winding number must be ~1 just behind it and ~0 just in front (at its centre and
near its three corners). A face can pass that probe and still be partly buried, where another
part of the surface cuts through it away from the probe spots (overlapping bodies meeting at a
shallow angle, self-intersections); so on a mesh with any failed probe, any non-manifold edge or
more than one body, every face that meets a face it shares no edge with (away from a shared
vertex) is found exactly (:mod:`equigrasp.objects.intersections`) and marked bad too. A clean single body skips that
search (its queries and build cost are unchanged). Query points whose closest feature is a bad
face, an edge / vertex touching one, or an edge not shared by exactly two faces (non-manifold,
or next to a left-out zero-area face), take their sign from libigl's fast winding number
instead (inside where it exceeds 1/2).

Gradients are analytic: d sdf / d q = sign * (q - c) / |q - c| (the unit direction from the
closest point c), falling back to the pseudonormal of the closest feature where |q - c| is
below ``ON_SURFACE_M``. The closest point's Jacobian is I - n n^T on a face, e e^T on an edge,
0 at a vertex.
"""

from __future__ import annotations

import igl
import numpy as np
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.objects.intersections import body_count, crossing_faces
from equigrasp.objects.validate import DEGENERATE_AREA_FRACTION

ON_SURFACE_M = 1e-9
_BARY_TOL = 1e-7

FACE, EDGE, VERTEX = 0, 1, 2


class MeshSDF:
    """Distance queries against one closed mesh, in the mesh's own frame (metres).

    Args:
        vertices: (V, 3) float, closed mesh in metres.
        faces: (F, 3) int, outward winding.

    Attributes:
        sign_method: ``"pseudonormal"`` (clean surface) or ``"hybrid"`` (winding number for
            points whose closest feature touches a defect: a face failing the probe or crossing
            another part of the surface, a non-manifold edge).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        faces = np.ascontiguousarray(faces, dtype=np.int64)
        cross = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
        double_area = np.linalg.norm(cross, axis=1)
        longest = float(np.ptp(vertices, axis=0).max())
        solid = double_area > 2.0 * DEGENERATE_AREA_FRACTION * longest**2
        self._V = vertices
        self._F = np.ascontiguousarray(faces[solid])
        self._face_normals = cross[solid] / double_area[solid, None]
        self._tree = igl.AABB()
        self._tree.init(self._V, self._F)
        self._edge_of_corner, self._edge_normals, edge_faces = _edge_normals(self._F, self._face_normals)
        self._vertex_normals = _vertex_normals(self._V, self._F, self._face_normals)
        self._winding: igl.FastWindingNumberBVH | None = None
        self._good_face = self._probe_faces(1e-5 * longest)
        self._suspect_edge = edge_faces != 2
        if not self._good_face.all() or self._suspect_edge.any() or body_count(self._F, len(vertices)) > 1:
            self._good_face &= ~crossing_faces(self._V, self._F)
        # suspect: edges not on exactly two faces or on a bad face; vertices of those, and of bad faces
        self._suspect_edge[self._edge_of_corner[~self._good_face].reshape(-1)] = True
        self._suspect_vertex = np.zeros(len(vertices), dtype=bool)
        self._suspect_vertex[self._F[~self._good_face].reshape(-1)] = True
        face_of, corner_of = np.nonzero(self._suspect_edge[self._edge_of_corner])
        self._suspect_vertex[self._F[face_of, (corner_of + 1) % 3]] = True
        self._suspect_vertex[self._F[face_of, (corner_of + 2) % 3]] = True
        self.sign_method = "pseudonormal" if self._good_face.all() and not self._suspect_edge.any() else "hybrid"

    def query(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """Signed distance, closest point, gradient and closest feature for each query point.

        Args:
            points: (N, 3) float64 in the mesh frame.

        Returns:
            dict with ``distance`` (N,) signed, negative inside; ``closest`` (N, 3) on the surface;
            ``gradient`` (N, 3) unit d distance / d point (the outward normal direction);
            ``feature`` (N,) FACE / EDGE / VERTEX; ``face`` (N,) index into the solid faces;
            ``axis`` (N, 3) face normal on faces, unit edge direction on edges (zero at vertices).
        """
        points = np.ascontiguousarray(points, dtype=np.float64)
        squared, face, closest = self._tree.squared_distance(self._V, self._F, points)
        feature, corner, top = self._classify(closest, face)
        surface_normal = self._feature_normal(face, feature, corner, top)
        offset = points - closest
        unsigned = np.sqrt(np.maximum(squared, 0.0))
        sign = np.where(np.einsum("ij,ij->i", offset, surface_normal) < 0.0, -1.0, 1.0)
        recheck = self._needs_winding(face, feature, corner, top)
        if recheck.any():
            sign[recheck] = np.where(self._winding_number(points[recheck]) > 0.5, -1.0, 1.0)
        on_surface = unsigned < ON_SURFACE_M
        safe = np.where(on_surface, 1.0, unsigned)[:, None]
        gradient = np.where(on_surface[:, None], surface_normal, sign[:, None] * offset / safe)
        return {
            "distance": sign * unsigned,
            "closest": closest,
            "gradient": gradient,
            "feature": feature,
            "face": face,
            "axis": self._feature_axis(face, feature, corner),
        }

    def _needs_winding(self, face, feature, corner, top) -> np.ndarray:
        """(N,) bool: the pseudonormal test is not valid for these points."""
        edge = self._edge_of_corner[face, corner]
        vertex = self._F[face, top]
        return (
            ((feature == FACE) & ~self._good_face[face])
            | ((feature == EDGE) & self._suspect_edge[edge])
            | ((feature == VERTEX) & self._suspect_vertex[vertex])
        )

    def _winding_number(self, points: np.ndarray, accuracy: float = 2.0) -> np.ndarray:
        """(N,) fast winding number (libigl; ``accuracy`` is its Barnes-Hut scale, 2 = default)."""
        if self._winding is None:
            self._winding = igl.FastWindingNumberBVH()
            self._winding.init(self._V, self._F, 2)
        return self._winding.winding_number(np.ascontiguousarray(points), accuracy)

    def _probe_faces(self, step: float) -> np.ndarray:
        """(F,) bool: the winding number is ~1 just behind and ~0 just in front of each face.

        Faces failing this lie inside the solid or cross another part of the surface
        (self-intersection, overlapping bodies, internal walls); the pseudonormal sign is not
        valid next to them.
        """
        corners = self._V[self._F]  # (F, 3, 3)
        centre = corners.mean(axis=1, keepdims=True)
        spots = np.concatenate([centre, 0.1 * centre + 0.9 * corners], axis=1)  # (F, 4, 3)
        offset = step * self._face_normals[:, None, :]
        probes = np.vstack([(spots - offset).reshape(-1, 3), (spots + offset).reshape(-1, 3)])
        winding = self._winding_number(probes, accuracy=1.0)  # values near 0 or 1: coarse is enough
        behind, front = winding.reshape(2, len(self._F), 4)
        return np.all((behind > 0.5) & (front < 0.5), axis=1)

    def _classify(self, closest: np.ndarray, face: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest feature from barycentric coordinates: (feature, smallest corner, largest corner)."""
        tri = self._V[self._F[face]]
        e1, e2, rel = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], closest - tri[:, 0]
        d00, d01, d11 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
        d20, d21 = (rel * e1).sum(1), (rel * e2).sum(1)
        denom = d00 * d11 - d01 * d01
        b1 = (d11 * d20 - d01 * d21) / denom
        b2 = (d00 * d21 - d01 * d20) / denom
        bary = np.column_stack([1.0 - b1 - b2, b1, b2])
        n_zero = (bary < _BARY_TOL).sum(axis=1)
        feature = np.select([n_zero >= 2, n_zero == 1], [VERTEX, EDGE], FACE)
        return feature, np.argmin(bary, axis=1), np.argmax(bary, axis=1)

    def _feature_normal(self, face, feature, corner, top) -> np.ndarray:
        """(N, 3) unit pseudonormal of the closest feature."""
        normal = self._face_normals[face].copy()
        on_edge = feature == EDGE
        normal[on_edge] = self._edge_normals[self._edge_of_corner[face[on_edge], corner[on_edge]]]
        at_vertex = feature == VERTEX
        normal[at_vertex] = self._vertex_normals[self._F[face[at_vertex], top[at_vertex]]]
        return normal

    def _feature_axis(self, face, feature, corner) -> np.ndarray:
        """(N, 3): face normal on faces, unit edge direction on edges, zero at vertices."""
        axis = self._face_normals[face].copy()
        on_edge = np.flatnonzero(feature == EDGE)
        a = self._F[face[on_edge], (corner[on_edge] + 1) % 3]
        b = self._F[face[on_edge], (corner[on_edge] + 2) % 3]
        direction = self._V[b] - self._V[a]
        axis[on_edge] = direction / np.linalg.norm(direction, axis=1, keepdims=True)
        axis[feature == VERTEX] = 0.0
        return axis


def _edge_normals(faces: np.ndarray, face_normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge id of each (face, corner) -- the edge opposite that corner --, unit edge normals, and
    the number of faces on each edge."""
    opposite = np.stack([faces[:, [1, 2]], faces[:, [2, 0]], faces[:, [0, 1]]], axis=1)  # (F, 3, 2)
    key = np.sort(opposite.reshape(-1, 2), axis=1)
    _, edge = np.unique(key, axis=0, return_inverse=True)
    edge = edge.reshape(-1)
    sums = np.zeros((int(edge.max()) + 1, 3))
    np.add.at(sums, edge, np.repeat(face_normals, 3, axis=0))
    return edge.reshape(-1, 3), _normalised(sums), np.bincount(edge, minlength=len(sums))


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray) -> np.ndarray:
    """Angle-weighted unit vertex normals (zero rows for unreferenced vertices)."""
    sums = np.zeros_like(vertices)
    for k in range(3):
        here = vertices[faces[:, k]]
        u = vertices[faces[:, (k + 1) % 3]] - here
        w = vertices[faces[:, (k + 2) % 3]] - here
        cos = (u * w).sum(1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        np.add.at(sums, faces[:, k], angle[:, None] * face_normals)
    return _normalised(sums)


def _normalised(rows: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(rows, axis=1, keepdims=True)
    return rows / np.where(norm > 0.0, norm, 1.0)


def _as_query(points: torch.Tensor) -> np.ndarray:
    """(N, 3) float64 copy of ``points`` (..., 3), checked."""
    if not isinstance(points, torch.Tensor) or points.shape[-1:] != (3,) or not points.is_floating_point():
        shape = tuple(points.shape) if isinstance(points, torch.Tensor) else type(points).__name__
        raise InvalidInputError(f"query points must be a float torch tensor of shape (..., 3), got {shape}")
    query = points.detach().to("cpu", torch.float64).reshape(-1, 3).numpy()
    if not np.isfinite(query).all():
        raise InvalidInputError("query points contain NaN or infinite values; check the upstream computation")
    return query


class SignedDistanceFn(torch.autograd.Function):
    """sdf(points) with the exact gradient; ``points`` (..., 3) -> (...)."""

    @staticmethod
    def forward(ctx, points: torch.Tensor, sdf: MeshSDF) -> torch.Tensor:
        result = sdf.query(_as_query(points))
        gradient = torch.from_numpy(result["gradient"]).to(points.device, points.dtype)
        ctx.save_for_backward(gradient.reshape(points.shape))
        return torch.from_numpy(result["distance"]).to(points.device, points.dtype).reshape(points.shape[:-1])

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out: torch.Tensor):
        (gradient,) = ctx.saved_tensors  # (..., 3), the shape of the points
        return grad_out[..., None] * gradient, None


class ClosestPointFn(torch.autograd.Function):
    """(closest (..., 3), normal (..., 3)); closest is differentiable, the normal is not."""

    @staticmethod
    def forward(ctx, points: torch.Tensor, sdf: MeshSDF):
        result = sdf.query(_as_query(points))
        like = dict(device=points.device, dtype=points.dtype)
        axis = torch.from_numpy(result["axis"]).to(**like)
        feature = torch.from_numpy(result["feature"]).to(points.device)
        ctx.save_for_backward(axis, feature)
        closest = torch.from_numpy(result["closest"]).to(**like).reshape(points.shape)
        normal = torch.from_numpy(result["gradient"]).to(**like).reshape(points.shape)
        ctx.mark_non_differentiable(normal)
        return closest, normal

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_closest: torch.Tensor, grad_normal: torch.Tensor):
        axis, feature = ctx.saved_tensors
        g = grad_closest.reshape(-1, 3)
        along = (g * axis).sum(-1, keepdim=True) * axis
        grad = torch.where((feature == FACE)[:, None], g - along, along)  # vertex rows: axis = 0
        return grad.reshape(grad_closest.shape), None

"""The Q1 (epsilon) grasp-quality metric of Ferrari and Canny (1992); numpy + scipy, no gradient.

For each contact ``x_i`` with INWARD unit normal ``n_i`` the friction cone is discretised into
``k`` edge forces with unit normal component,

    f_ij = n_i + mu (cos a_j u_i + sin a_j v_i),   a_j = 2 pi j / k,

and each gives the wrench ``w_ij = (f_ij, (x_i - c) x f_ij / L)``. Q1 is the distance from the
origin to the boundary of the convex hull of all ``w_ij`` (scipy ``ConvexHull``, Qhull): the
largest ball of wrenches the grasp can resist with a total normal force of 1 (the L1 / "sum"
variant). Q1 = 0 when the origin is not strictly inside the hull, including hulls of rank
below 6 (e.g. two frictionless contacts).

Units and scale: forces are per unit normal force (dimensionless); torques are divided by the
length ``L`` (``torque_length``), so Q1 is dimensionless. Default ``L`` = the largest distance of
the grasp's contacts from ``c``, which makes Q1 invariant to scaling the contacts about ``c``;
pass a fixed ``L`` (e.g. the object's largest radius about its centroid) to compare grasps on one
object on the same scale. Q1 with ``L`` is identical to Q1 of the scaled geometry
``x / L`` with ``L = 1``.

Tangent bases ``(u_i, v_i)`` are built from the grasp itself (``u_i`` along the projection onto
the tangent plane of the farthest-projecting other contact offset ``x_j - x_i``; ``v_i =
n_i x u_i``), so Q1 is exactly invariant to rotating contacts, normals and centre together; only
when every other contact lies on the normal line is a fixed axis used instead.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import ConvexHull, QhullError

from equigrasp.errors import InvalidInputError

_INSIDE_TOL = 1e-12


def _as_numpy(x, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 3 or a.shape[-1] != 3:
        raise InvalidInputError(f"{name} must be (B, M, 3), got {a.shape}; add a batch dimension with x[None]")
    if not np.isfinite(a).all():
        raise InvalidInputError(f"{name} has NaN or inf entries")
    return a


def tangent_basis(contacts: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation-equivariant tangent axes ``u, v`` (M, 3) of one grasp's contacts (M, 3), normals (M, 3)."""
    offsets = contacts[None, :, :] - contacts[:, None, :]  # [i, j] = x_j - x_i
    tangential = offsets - (offsets * normals[:, None]).sum(-1, keepdims=True) * normals[:, None]
    length = np.linalg.norm(tangential, axis=-1)  # (M, M)
    best = length.argmax(axis=1)
    rows = np.arange(len(contacts))
    u = tangential[rows, best]
    degenerate = length[rows, best] <= 1e-9
    if degenerate.any():  # fall back to the world axis least aligned with n
        axis = np.eye(3)[np.abs(normals[degenerate]).argmin(axis=1)]
        u[degenerate] = axis - (axis * normals[degenerate]).sum(-1, keepdims=True) * normals[degenerate]
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    return u, np.cross(normals, u)


def cone_edge_forces(contacts: np.ndarray, normals: np.ndarray, mu: float, num_edges: int) -> np.ndarray:
    """Edge forces (M, k, 3) of one grasp's discretised friction cones (unit normal component).

    With ``mu = 0`` every cone is the single ray ``n_i`` (k = 1).
    """
    if mu == 0.0:
        return normals[:, None, :].copy()
    u, v = tangent_basis(contacts, normals)
    a = 2.0 * np.pi * np.arange(num_edges) / num_edges
    return normals[:, None] + mu * (np.cos(a)[None, :, None] * u[:, None] + np.sin(a)[None, :, None] * v[:, None])


def grasp_wrench_points(contacts: np.ndarray, normals: np.ndarray, mu: float, num_edges: int,
                        center: np.ndarray, torque_length: float) -> np.ndarray:
    """The (M k, 6) primitive wrenches ``(f_ij, (x_i - c) x f_ij / L)`` of one grasp."""
    f = cone_edge_forces(contacts, normals, mu, num_edges)
    r = np.broadcast_to((contacts - center)[:, None], f.shape)
    return np.concatenate([f, np.cross(r, f) / torque_length], axis=-1).reshape(-1, 6)


def hull_margin(wrenches: np.ndarray) -> float:
    """Distance from the origin to the boundary of ``conv(wrenches)`` (K, 6); 0 unless strictly inside."""
    if len(wrenches) < 7 or np.linalg.matrix_rank(wrenches - wrenches.mean(0), tol=1e-10) < 6:
        return 0.0
    try:
        hull = ConvexHull(wrenches)
    except QhullError:
        return 0.0
    offsets = hull.equations[:, -1]  # facet: normal . w + offset <= 0 inside, |normal| = 1
    return float(-offsets.max()) if offsets.max() < -_INSIDE_TOL else 0.0


def q1_epsilon(contacts, normals, mu: float, *, num_edges: int = 8, center=None,
               torque_length: float | np.ndarray | None = None) -> np.ndarray:
    """Q1 epsilon quality (B,) of B grasps (module docstring); not differentiable.

    Args:
        contacts: (B, M, 3) contact points, object frame (m); numpy or torch.
        normals: (B, M, 3) INWARD unit normals (into the object).
        mu: friction coefficient >= 0.
        num_edges: edges per friction cone (k >= 3).
        center: torque reference (3,) or (B, 3), e.g. the object's centroid; None: the origin.
        torque_length: ``L`` (m), scalar or (B,); None: per grasp, the largest ``|x_i - c|``.

    Returns:
        (B,) float64 >= 0.
    """
    x, n = _as_numpy(contacts, "contacts"), _as_numpy(normals, "normals")
    if x.shape != n.shape:
        raise InvalidInputError(f"contacts {x.shape} and normals {n.shape} must have the same shape")
    if not float(mu) >= 0.0:
        raise InvalidInputError(f"mu must be >= 0, got {mu!r}")
    if int(num_edges) != num_edges or num_edges < 3:
        raise InvalidInputError(f"num_edges must be an integer >= 3, got {num_edges!r}")
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    c = np.broadcast_to(np.zeros(3) if center is None else np.asarray(center, dtype=np.float64), (len(x), 3))
    if torque_length is None:
        L = np.linalg.norm(x - c[:, None], axis=-1).max(axis=1)
    else:
        L = np.broadcast_to(np.asarray(torque_length, dtype=np.float64), (len(x),))
    if not (L > 0).all():
        raise InvalidInputError("torque_length must be > 0 (contacts all at the centre give no torque scale)")
    return np.array([hull_margin(grasp_wrench_points(x[b], n[b], float(mu), int(num_edges), c[b], float(L[b])))
                     for b in range(len(x))])

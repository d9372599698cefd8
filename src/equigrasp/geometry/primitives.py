"""Signed distances to MuJoCo collision primitives (negative inside), batched and differentiable.

Points ``(..., N, 3)`` are in the primitive's local frame (use :func:`points_to_frame`); shape
parameters have batch shape ``(...)`` (scalars broadcast) and results are ``(..., N)`` in metres.
MuJoCo geom conventions (``size`` attribute):

- ``sphere``: ``size = [radius]``
- ``capsule``: ``size = [radius, half_length]``: a segment from ``z = -half_length`` to
  ``+half_length`` on the local z axis, swept by a ball of ``radius`` (total length
  ``2 (half_length + radius)``)
- ``cylinder``: ``size = [radius, half_length]``, axis local z, flat caps at ``z = +-half_length``
- ``box``: ``size = half extents [hx, hy, hz]``
- ``ellipsoid``: ``size = radii [rx, ry, rz]``

Sphere, capsule, cylinder and box are exact closed forms. The ellipsoid distance is exact up to
floating point too: the closest point solves ``sum_i (r_i y_i / (t + r_i^2))^2 = 1`` (Eberly),
found by 64 bisection steps in float64; its sign comes from ``|p / r| < 1`` and is exact. Its
gradient with respect to the points is the exact unit direction to the closest point; no
gradient flows to the ellipsoid radii.
"""

from __future__ import annotations

import torch

from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.geometry.so3 import check_last_dims, safe_norm

PRIMITIVES = ("sphere", "capsule", "cylinder", "box", "ellipsoid")
_BISECTION_STEPS = 64


def _param(value: torch.Tensor | float, points: torch.Tensor, name: str) -> torch.Tensor:
    v = torch.as_tensor(value, dtype=points.dtype, device=points.device)
    if not bool(torch.all(v > 0)):
        raise InvalidInputError(f"{name} must be > 0 (metres), got {value}")
    return v


def points_to_frame(p_world: torch.Tensor, R_world_geom: torch.Tensor, t_world_geom: torch.Tensor) -> torch.Tensor:
    """World points ``(..., N, 3)`` -> geom frame: ``R^T (p - t)`` for the pose ``T_world_geom = (R, t)``."""
    check_last_dims(p_world, (3,), "p_world")
    check_last_dims(R_world_geom, (3, 3), "R_world_geom")
    check_last_dims(t_world_geom, (3,), "t_world_geom")
    return (p_world - t_world_geom[..., None, :]) @ R_world_geom


def sdf_sphere(points: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
    """``|p| - radius``; ``points (..., N, 3)``, ``radius (...)`` -> ``(..., N)``."""
    check_last_dims(points, (3,), "points")
    return safe_norm(points) - _param(radius, points, "radius")[..., None]


def sdf_capsule(points: torch.Tensor, radius: torch.Tensor | float, half_length: torch.Tensor | float) -> torch.Tensor:
    """Distance to the segment ``z in [-half_length, half_length]`` on local z, minus ``radius``."""
    check_last_dims(points, (3,), "points")
    r = _param(radius, points, "radius")[..., None]
    h = _param(half_length, points, "half_length")[..., None]
    z = points[..., 2]
    axis_z = torch.maximum(torch.minimum(z, h), -h)
    offset = torch.stack([points[..., 0], points[..., 1], z - axis_z], dim=-1)
    return safe_norm(offset) - r


def _inside_outside(excess: torch.Tensor) -> torch.Tensor:
    """Combine per-axis excess distances ``(..., N, m)`` into an exact box-like SDF ``(..., N)``."""
    outside = safe_norm(excess.clamp_min(0.0))
    inside = excess.max(dim=-1).values.clamp_max(0.0)
    return outside + inside


def sdf_box(points: torch.Tensor, half_extents: torch.Tensor | float) -> torch.Tensor:
    """Box ``|x| <= hx, |y| <= hy, |z| <= hz``; ``half_extents (..., 3)`` (MuJoCo box size)."""
    check_last_dims(points, (3,), "points")
    h = _param(half_extents, points, "half_extents")
    h = h.expand(3) if h.dim() == 0 else h
    return _inside_outside(points.abs() - h[..., None, :])


def sdf_cylinder(points: torch.Tensor, radius: torch.Tensor | float, half_length: torch.Tensor | float) -> torch.Tensor:
    """Solid cylinder of ``radius`` about local z with caps at ``z = +-half_length``."""
    check_last_dims(points, (3,), "points")
    r = _param(radius, points, "radius")[..., None]
    h = _param(half_length, points, "half_length")[..., None]
    radial = safe_norm(points[..., :2]) - r
    axial = points[..., 2].abs() - h
    return _inside_outside(torch.stack([radial, axial], dim=-1))


def _ellipsoid_closest_point(y: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """Closest surface point to ``y >= 0`` (first octant), float64, no gradient; ``(..., N, 3)``."""
    r2 = r * r
    tiny = torch.finfo(y.dtype).tiny
    r2_min, i_min = r2.min(dim=-1, keepdim=True)
    lo = -r2_min.expand(*y.shape[:-1], 1)[..., 0]
    hi = (r.max(dim=-1, keepdim=True).values * safe_norm(y)[..., None])[..., 0].clamp_min(0.0)
    for _ in range(_BISECTION_STEPS):  # largest root of F(t) = sum (r y / (t + r^2))^2 - 1 on (-r_min^2, inf)
        mid = 0.5 * (lo + hi)
        F = ((r * y / (mid[..., None] + r2).clamp_min(tiny)) ** 2).sum(-1) - 1.0
        lo, hi = torch.where(F > 0, mid, lo), torch.where(F > 0, hi, mid)
    t = 0.5 * (lo + hi)
    x = r2 * y / (t[..., None] + r2).clamp_min(tiny)
    # At t -> -r_min^2 (points inside, on the minor-axis plane) the formula is 0/0 on that axis:
    # take that coordinate from the surface equation instead.
    others = ((x / r) ** 2).sum(-1, keepdim=True) - (torch.take_along_dim(x / r, i_min, dim=-1)) ** 2
    x_min_surface = torch.take_along_dim(r, i_min, dim=-1) * torch.sqrt((1.0 - others).clamp_min(0.0))
    degenerate = (t[..., None] + r2_min) < 1e-12 * r2_min
    x_min = torch.where(degenerate, x_min_surface, torch.take_along_dim(x, i_min, dim=-1))
    return x.scatter(-1, i_min.expand(*x.shape[:-1], 1), x_min)


def sdf_ellipsoid(points: torch.Tensor, radii: torch.Tensor | float) -> torch.Tensor:
    """Ellipsoid ``sum (p_i / r_i)^2 <= 1``; ``radii (..., 3)`` (MuJoCo ellipsoid size); exact (see module)."""
    check_last_dims(points, (3,), "points")
    r = _param(radii, points, "radii")
    r = (r.expand(3) if r.dim() == 0 else r)[..., None, :].to(torch.float64)
    p = points.to(torch.float64)
    r = r.expand(*torch.broadcast_shapes(r.shape[:-2], p.shape[:-2]), 1, 3)
    with torch.no_grad():
        closest = torch.where(p < 0, -1.0, 1.0).to(p.dtype) * _ellipsoid_closest_point(p.abs(), r)
        inside = ((p / r) ** 2).sum(-1) < 1.0
    dist = safe_norm(p - closest)
    return torch.where(inside, -dist, dist).to(points.dtype)


def primitive_sdf(kind: str, size: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """SDF of a MuJoCo geom ``kind`` with MuJoCo ``size (..., 3)`` (unused entries ignored)."""
    check_last_dims(size, (3,), "size")
    if kind == "sphere":
        return sdf_sphere(points, size[..., 0])
    if kind == "capsule":
        return sdf_capsule(points, size[..., 0], size[..., 1])
    if kind == "cylinder":
        return sdf_cylinder(points, size[..., 0], size[..., 1])
    if kind == "box":
        return sdf_box(points, size)
    if kind == "ellipsoid":
        return sdf_ellipsoid(points, size)
    raise UnknownNameError(f"unknown primitive {kind!r}; registered: {', '.join(PRIMITIVES)}")

"""Coulomb friction cones: decomposition, exact projection, EquiDexFlow's soft map, violation.

A contact force ``f`` (on the object) with INWARD unit normal ``n`` (into the object: the
direction a finger pushes) splits into ``f_n = f . n`` and ``f_t = f - f_n n``. The friction
cone is ``K_mu = {f : |f_t| <= mu f_n}`` (which implies ``f_n >= 0``).

Exact Euclidean projection onto ``K_mu`` (closed form for a second-order cone of half-angle
``atan(mu)``), with ``s = |f_t|``:

* ``s <= mu f_n``: ``f`` is in the cone, unchanged;
* ``mu s <= -f_n``: ``f`` is in the polar cone, projected to 0;
* otherwise onto the boundary ray through ``f_t``:
  ``P(f) = (f_n + mu s) / (1 + mu^2) * (n + mu f_t / s)``.
"""

from __future__ import annotations

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import safe_norm
from equigrasp.physics._checks import non_negative, same_shape


def _check(forces: torch.Tensor, normals: torch.Tensor, mu: float) -> float:
    for name, x in (("forces", forces), ("normals", normals)):
        if not isinstance(x, torch.Tensor) or x.dim() < 1 or x.shape[-1] != 3 or not x.is_floating_point():
            raise InvalidInputError(f"{name} must be a float tensor (..., 3), got {getattr(x, 'shape', type(x))}")
    same_shape(normals, forces, "normals", "forces")
    return non_negative(mu, "mu")


def decompose_force(forces: torch.Tensor, normals: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Normal component ``f_n (...)`` and tangential part ``f_t (..., 3)`` of forces (..., 3).

    ``normals`` (..., 3) are inward unit normals.
    """
    same_shape(normals, forces, "normals", "forces")
    f_n = (forces * normals).sum(-1)
    return f_n, forces - f_n[..., None] * normals


def project_friction_cone(forces: torch.Tensor, normals: torch.Tensor, mu: float) -> torch.Tensor:
    """Exact Euclidean projection of forces (..., 3) onto their friction cones (module formula).

    Args:
        forces: (..., 3) contact forces on the object (N), object frame.
        normals: (..., 3) inward unit normals.
        mu: friction coefficient >= 0 (0: the cone is the ray along ``n``).

    Returns:
        (..., 3) the nearest force in the cone; differentiable (almost everywhere).
    """
    mu = _check(forces, normals, mu)
    f_n, f_t = decompose_force(forces, normals)
    s = safe_norm(f_t)
    inside = s <= mu * f_n
    polar = mu * s <= -f_n
    scale = (f_n + mu * s) / (1.0 + mu * mu)
    t_hat = f_t / torch.where(s > 0, s, torch.ones_like(s))[..., None]
    boundary = scale[..., None] * (normals + mu * t_hat)
    out = torch.where(polar[..., None], torch.zeros_like(forces), boundary)
    return torch.where(inside[..., None], forces, out)


def soft_cone_map(raw_forces: torch.Tensor, normals: torch.Tensor, mu: float = 0.5) -> torch.Tensor:
    """EquiDexFlow's force-head output map ``K_mu`` (method notes §9.2); not a projection.

    ``phi = f . n``, ``f_n = softplus(phi)``, ``f_t = f - phi n``,
    ``s = min(1, mu f_n / max(|f_t|, 1e-8))``, result ``f_n n + s f_t``: always strictly inside
    or on the cone with ``f_n > 0``. ``raw_forces``, ``normals`` (inward, unit): (..., 3).
    """
    mu = _check(raw_forces, normals, mu)
    phi, f_t = decompose_force(raw_forces, normals)
    f_n = torch.nn.functional.softplus(phi)
    s = torch.clamp(mu * f_n / safe_norm(f_t).clamp_min(1e-8), max=1.0)
    return f_n[..., None] * normals + s[..., None] * f_t


def friction_cone_violation(forces: torch.Tensor, normals: torch.Tensor, mu: float) -> torch.Tensor:
    """``relu(|f_t| - mu f_n) + relu(-f_n)`` per contact (...), newtons (EquiDexFlow ``L_mu`` term)."""
    mu = _check(forces, normals, mu)
    f_n, f_t = decompose_force(forces, normals)
    return torch.relu(safe_norm(f_t) - mu * f_n) + torch.relu(-f_n)


def violates_friction_cone(forces: torch.Tensor, normals: torch.Tensor, mu: float,
                           tolerance: float = 1e-6) -> torch.Tensor:
    """Bool (...): ``|f_t| > mu f_n + tol`` or ``f_n < -tol`` (EquiDexFlow's FVR test)."""
    mu = _check(forces, normals, mu)
    tol = non_negative(tolerance, "tolerance")
    f_n, f_t = decompose_force(forces, normals)
    return (safe_norm(f_t) > mu * f_n + tol) | (f_n < -tol)

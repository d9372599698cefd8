"""Contact wrenches and the wrench residual of given contacts and forces (EquiDexFlow).

A force ``f_i`` at contact ``x_i`` exerts on the object the wrench ``w_i = (f_i, (x_i - c) x f_i)``
about the centre ``c`` (force first, N; torque second, N m). The residual of a grasp holding
an object under an external wrench ``w_ext`` (e.g. gravity, :func:`gravity_wrench`) is

    r = | sum_i m_i w_i + w_ext |     (EquiDexFlow method notes §11.1 and §13)

with ``m_i`` an optional validity mask. With ``torque_length = L`` every torque (the external
one too) is divided by ``L``, so both halves are in newtons: EquiDexFlow's training loss uses
the object's bounding-box diagonal and re-centred contacts; its reported metric uses ``L = 1``
(unscaled, mixing N and N m) and the object-file origin.
"""

from __future__ import annotations

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import safe_norm
from equigrasp.physics._checks import batched_points, positive, relative_to_center, same_shape

STANDARD_GRAVITY = 9.81  # m/s^2, EquiDexFlow's g


def contact_wrenches(contacts: torch.Tensor, forces: torch.Tensor, *, center: torch.Tensor | None = None,
                     torque_length: float = 1.0) -> torch.Tensor:
    """Per-contact wrenches (B, M, 6) = ``(f_i, (x_i - c) x f_i / L)``.

    Args:
        contacts: (B, M, 3) contact points; forces: (B, M, 3) forces on the object; object frame.
        center: torque reference (3,) or (B, 3); None: the object frame origin.
        torque_length: ``L`` (m) dividing the torques; 1: torques in N m.
    """
    same_shape(forces, contacts, "forces", "contacts")
    f = batched_points(forces, "forces")
    x = relative_to_center(batched_points(contacts, "contacts"), center)
    L = positive(torque_length, "torque_length")
    return torch.cat([f, torch.cross(x, f, dim=-1) / L], dim=-1)


def net_wrench(contacts: torch.Tensor, forces: torch.Tensor, *, mask: torch.Tensor | None = None,
               center: torch.Tensor | None = None, torque_length: float = 1.0) -> torch.Tensor:
    """Net contact wrench (B, 6) = ``sum_i m_i w_i``; ``mask`` (B, M) bool/float or None (all valid)."""
    w = contact_wrenches(contacts, forces, center=center, torque_length=torque_length)
    if mask is not None:
        if mask.shape != w.shape[:2]:
            raise InvalidInputError(f"mask must be (B, M) = {tuple(w.shape[:2])}, got {tuple(mask.shape)}")
        w = w * mask.to(w.dtype)[..., None]
    return w.sum(dim=1)


def gravity_wrench(mass: float, *, gravity: float = STANDARD_GRAVITY, direction=(0.0, 0.0, -1.0),
                   dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Gravity's wrench (6,) on an object of ``mass`` kg about its centre of mass: ``(m g d, 0)``.

    ``direction`` is the unit "down" vector in the object frame (default ``-z``).
    """
    d = torch.as_tensor(direction, dtype=torch.float64)
    if d.shape != (3,) or not torch.isfinite(d).all() or float(d.norm()) == 0.0:
        raise InvalidInputError(f"direction must be a non-zero 3-vector, got {direction!r}")
    force = positive(mass, "mass") * positive(gravity, "gravity") * d / d.norm()
    return torch.cat([force, torch.zeros(3, dtype=torch.float64)]).to(dtype)


def wrench_residual(contacts: torch.Tensor, forces: torch.Tensor, external_wrench: torch.Tensor | None = None, *,
                    mask: torch.Tensor | None = None, center: torch.Tensor | None = None,
                    torque_length: float = 1.0) -> torch.Tensor:
    """``|sum_i m_i (f_i, (x_i - c) x f_i) + w_ext|`` per grasp, torques divided by ``L``: (B,).

    Args:
        contacts, forces: (B, M, 3), object frame (m, N).
        external_wrench: (6,) or (B, 6) in physical units (N, N m about ``center``), or None.
        mask, center, torque_length: as in :func:`net_wrench`.

    Returns:
        (B,) in N (torque part in N m when ``torque_length`` is 1); differentiable. Square it
        and average for EquiDexFlow's ``L_W``.
    """
    w = net_wrench(contacts, forces, mask=mask, center=center, torque_length=torque_length)
    if external_wrench is not None:
        ext = torch.as_tensor(external_wrench, dtype=w.dtype, device=w.device)
        if ext.shape not in ((6,), w.shape):
            raise InvalidInputError(f"external_wrench must be (6,) or (B, 6), got {tuple(ext.shape)}")
        scale = torch.tensor([1.0, 1.0, 1.0] + [1.0 / torque_length] * 3, dtype=w.dtype, device=w.device)
        w = w + ext * scale
    return safe_norm(w)

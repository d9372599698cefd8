"""Rigid motions SE(3) as ``(R, t)`` pairs, twists, and the SO(3) Jacobians.

A pose ``T_a_b = (R_a_b (..., 3, 3), t_a_b (..., 3))`` maps ``p_b`` to ``p_a = R_a_b p_b + t_a_b``.

**Twist ordering is (v, omega)**: ``xi (..., 6) = (v, omega)``, translation part first, as in
Sola et al. 2018 ("A micro Lie theory") and Sophus. ``exp(xi) = (exp(omega), V(omega) v)`` with
``V = J_l`` the left Jacobian of SO(3).

SO(3) Jacobians (``theta = |phi|``, ``K = hat(phi)``):

- right: ``exp(phi + d) ~= exp(phi) exp(J_r(phi) d)``,  ``J_r = I - B K + C K^2``
- left:  ``exp(phi + d) ~= exp(J_l(phi) d) exp(phi)``,  ``J_l = I + B K + C K^2 = J_r^T``
- inverses: ``J_l^-1 = I - K/2 + D K^2``, ``J_r^-1 = I + K/2 + D K^2``

with the stable coefficients of :func:`equigrasp.geometry.so3.rotation_coefficients`.
The Munthe-Kaas integrators need ``dexp^-1 = J_r^-1`` (right-trivialised) or ``J_l^-1``.
"""

from __future__ import annotations

import torch

from equigrasp.geometry import so3
from equigrasp.geometry.so3 import check_last_dims


def _jacobian(phi: torch.Tensor, sign_k: float, inverse: bool) -> torch.Tensor:
    check_last_dims(phi, (3,), "phi")
    K = so3.hat(phi)
    theta2 = (phi * phi).sum(-1)
    eye = torch.eye(3, dtype=phi.dtype, device=phi.device)
    if inverse:
        (D,) = so3.rotation_coefficients(theta2, "D")
        return eye - 0.5 * sign_k * K + D[..., None, None] * (K @ K)
    B, C = so3.rotation_coefficients(theta2, "BC")
    return eye + sign_k * B[..., None, None] * K + C[..., None, None] * (K @ K)


def so3_left_jacobian(phi: torch.Tensor) -> torch.Tensor:
    """``J_l(phi)``, ``phi (..., 3) -> (..., 3, 3)``; equals the SE(3) ``V`` matrix."""
    return _jacobian(phi, 1.0, inverse=False)


def so3_right_jacobian(phi: torch.Tensor) -> torch.Tensor:
    """``J_r(phi) = J_l(-phi)``, ``phi (..., 3) -> (..., 3, 3)``."""
    return _jacobian(phi, -1.0, inverse=False)


def so3_left_jacobian_inverse(phi: torch.Tensor) -> torch.Tensor:
    """``J_l(phi)^-1``, closed form, valid for angles below ``2 pi``; ``(..., 3) -> (..., 3, 3)``."""
    return _jacobian(phi, 1.0, inverse=True)


def so3_right_jacobian_inverse(phi: torch.Tensor) -> torch.Tensor:
    """``J_r(phi)^-1``, closed form, valid for angles below ``2 pi``; ``(..., 3) -> (..., 3, 3)``."""
    return _jacobian(phi, -1.0, inverse=True)


def se3_exp(xi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Twist ``xi = (v, omega) (..., 6)`` -> pose ``(R (..., 3, 3), t (..., 3))``, ``t = J_l(omega) v``."""
    check_last_dims(xi, (6,), "xi")
    v, omega = xi[..., :3], xi[..., 3:]
    t = (so3_left_jacobian(omega) @ v[..., None])[..., 0]
    return so3.exp(omega), t


def se3_log(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Pose ``(R (..., 3, 3), t (..., 3))`` -> twist ``(v, omega) (..., 6)``, ``v = J_l(omega)^-1 t``."""
    check_last_dims(t, (3,), "t")
    omega = so3.log(R)
    v = (so3_left_jacobian_inverse(omega) @ t[..., None])[..., 0]
    return torch.cat([v, omega], dim=-1)


def se3_compose(
    R_a_b: torch.Tensor, t_a_b: torch.Tensor, R_b_c: torch.Tensor, t_b_c: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``T_a_c = T_a_b T_b_c``: ``(R_a_b R_b_c, R_a_b t_b_c + t_a_b)``; batch dims broadcast."""
    check_last_dims(R_a_b, (3, 3), "R_a_b")
    check_last_dims(R_b_c, (3, 3), "R_b_c")
    return R_a_b @ R_b_c, (R_a_b @ t_b_c[..., None])[..., 0] + t_a_b


def se3_inverse(R_a_b: torch.Tensor, t_a_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``T_b_a = T_a_b^-1 = (R^T, -R^T t)``."""
    check_last_dims(R_a_b, (3, 3), "R_a_b")
    check_last_dims(t_a_b, (3,), "t_a_b")
    R_b_a = R_a_b.transpose(-1, -2)
    return R_b_a, -(R_b_a @ t_a_b[..., None])[..., 0]


def se3_apply(R_a_b: torch.Tensor, t_a_b: torch.Tensor, p_b: torch.Tensor) -> torch.Tensor:
    """``p_a = R_a_b p_b + t_a_b`` for points ``p_b (..., N, 3)``; pose batch dims ``(...)`` broadcast."""
    check_last_dims(R_a_b, (3, 3), "R_a_b")
    check_last_dims(t_a_b, (3,), "t_a_b")
    check_last_dims(p_b, (3,), "p_b")
    return p_b @ R_a_b.transpose(-1, -2) + t_a_b[..., None, :]


def se3_to_matrix(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """``(R (..., 3, 3), t (..., 3))`` -> homogeneous ``(..., 4, 4)``."""
    check_last_dims(R, (3, 3), "R")
    check_last_dims(t, (3,), "t")
    batch = torch.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    top = torch.cat([R.expand(*batch, 3, 3), t.expand(*batch, 3)[..., None]], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def se3_from_matrix(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Homogeneous ``(..., 4, 4)`` -> ``(R (..., 3, 3), t (..., 3))``; the last row is not checked."""
    check_last_dims(T, (4, 4), "T")
    return T[..., :3, :3], T[..., :3, 3]


def se3_adjoint(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Adjoint ``(..., 6, 6)`` for the (v, omega) ordering: ``[[R, hat(t) R], [0, R]]``.

    ``T exp(xi) T^-1 = exp(Ad_T xi)``.
    """
    check_last_dims(R, (3, 3), "R")
    check_last_dims(t, (3,), "t")
    R, tR = torch.broadcast_tensors(R, so3.hat(t) @ R)
    top = torch.cat([R, tR], dim=-1)
    bottom = torch.cat([torch.zeros_like(R), R], dim=-1)
    return torch.cat([top, bottom], dim=-2)

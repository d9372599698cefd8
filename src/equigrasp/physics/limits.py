"""Joint-limit violation (DexGraspNet ``E_joints``)."""

from __future__ import annotations

import torch

from equigrasp.errors import InvalidInputError


def joint_limit_violation(joints: torch.Tensor, limits: torch.Tensor) -> torch.Tensor:
    """Per-joint violation ``relu(q - upper) + relu(lower - q)``.

    Args:
        joints: (B, K) joint values (rad, or m for slide joints).
        limits: (K, 2) ``[lower, upper]`` per joint, e.g. ``hand.joint_limits``.

    Returns:
        (B, K), zero inside the limits, differentiable in ``joints``.
    """
    if not isinstance(joints, torch.Tensor) or joints.dim() != 2 or not joints.is_floating_point():
        raise InvalidInputError(f"joints must be a float tensor (B, K), got {getattr(joints, 'shape', type(joints))}")
    limits = torch.as_tensor(limits, dtype=joints.dtype, device=joints.device)
    if limits.shape != (joints.shape[1], 2):
        raise InvalidInputError(f"limits must be (K={joints.shape[1]}, 2) [lower, upper], got {tuple(limits.shape)}")
    if bool((limits[:, 0] > limits[:, 1]).any()):
        raise InvalidInputError("limits must have lower <= upper in every row")
    return torch.relu(joints - limits[:, 1]) + torch.relu(limits[:, 0] - joints)


def joint_limit_energy(joints: torch.Tensor, limits: torch.Tensor) -> torch.Tensor:
    """DexGraspNet ``E_joints``: sum over joints of :func:`joint_limit_violation`, (B,)."""
    return joint_limit_violation(joints, limits).sum(dim=-1)

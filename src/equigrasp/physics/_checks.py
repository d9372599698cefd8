"""Input checks shared by the physics terms (shapes, batch sizes, dtypes)."""

from __future__ import annotations

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import check_last_dims


def batched_points(points: torch.Tensor, name: str) -> torch.Tensor:
    """``points`` as ``(B, N, 3)``; raises unless it is a float tensor ``(B, N, 3)``."""
    check_last_dims(points, (3,), name)
    if points.dim() != 3:
        raise InvalidInputError(f"{name} must be (B, N, 3), got {tuple(points.shape)}; "
                                "add a batch dimension with x[None]")
    return points


def cloud_for_batch(points: torch.Tensor, batch: int, name: str) -> torch.Tensor:
    """An object cloud ``(N, 3)`` (shared by all grasps) or ``(B, N, 3)`` as ``(B, N, 3)``."""
    check_last_dims(points, (3,), name)
    if points.dim() == 2:
        return points[None].expand(batch, -1, -1)
    if points.dim() != 3 or points.shape[0] not in (1, batch):
        raise InvalidInputError(f"{name} must be (N, 3) or (B={batch}, N, 3), got {tuple(points.shape)}")
    return points.expand(batch, -1, -1)


def same_shape(a: torch.Tensor, b: torch.Tensor, name_a: str, name_b: str) -> None:
    """Raise unless ``a`` and ``b`` have equal shapes."""
    if a.shape != b.shape:
        raise InvalidInputError(f"{name_a} {tuple(a.shape)} and {name_b} {tuple(b.shape)} must have the same shape")


def positive(value: float, name: str) -> float:
    """``value`` as a float; raises unless it is finite and > 0."""
    v = float(value)
    if not v > 0 or v == float("inf"):
        raise InvalidInputError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def non_negative(value: float, name: str) -> float:
    """``value`` as a float; raises unless it is finite and >= 0."""
    v = float(value)
    if not v >= 0 or v == float("inf"):
        raise InvalidInputError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def relative_to_center(points: torch.Tensor, center: torch.Tensor | None) -> torch.Tensor:
    """Points (B, M, 3) minus ``center`` ((3,), (B, 3), or None for the object frame origin)."""
    if center is None:
        return points
    c = torch.as_tensor(center, dtype=points.dtype, device=points.device)
    if c.shape not in ((3,), (points.shape[0], 3)):
        raise InvalidInputError(f"center must be (3,) or (B={points.shape[0]}, 3), got {tuple(c.shape)}")
    return points - (c[None, None] if c.dim() == 1 else c[:, None])

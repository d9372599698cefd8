"""Similarity transforms SIM(3): ``x' = s R x + t`` (uniform scale, rotation, translation)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import check_last_dims


@dataclass(frozen=True)
class Sim3:
    """A batch of similarity transforms ``T_a_b``: ``p_a = scale * rotation @ p_b + translation``.

    Attributes:
        scale: ``(...)``, positive.
        rotation: ``(..., 3, 3)``.
        translation: ``(..., 3)``.

    All three share the batch shape ``(...)`` (use :meth:`identity` or broadcast before building).
    """

    scale: torch.Tensor
    rotation: torch.Tensor
    translation: torch.Tensor

    def __post_init__(self) -> None:
        check_last_dims(self.rotation, (3, 3), "rotation")
        check_last_dims(self.translation, (3,), "translation")
        batch = self.rotation.shape[:-2]
        if tuple(self.scale.shape) != tuple(batch) or tuple(self.translation.shape[:-1]) != tuple(batch):
            raise InvalidInputError(
                f"Sim3 parts disagree on the batch shape: scale {tuple(self.scale.shape)}, rotation "
                f"{tuple(self.rotation.shape)}, translation {tuple(self.translation.shape)}; expected "
                f"(...), (..., 3, 3), (..., 3) with one (...) - broadcast them first"
            )
        if not bool(torch.all(self.scale > 0)):
            raise InvalidInputError("Sim3 scale must be > 0 everywhere; a reflection or collapse is not a similarity")

    @classmethod
    def identity(cls, batch_shape: tuple[int, ...] = (), dtype: torch.dtype = torch.float32) -> Sim3:
        """Identity transforms with batch shape ``batch_shape``."""
        eye = torch.eye(3, dtype=dtype).expand(*batch_shape, 3, 3).clone()
        return cls(torch.ones(batch_shape, dtype=dtype), eye, torch.zeros(*batch_shape, 3, dtype=dtype))

    @property
    def batch_shape(self) -> torch.Size:
        return self.scale.shape

    def apply(self, points: torch.Tensor) -> torch.Tensor:
        """Map points ``(..., N, 3)`` in frame b to frame a: ``s R p + t`` (batch dims broadcast)."""
        check_last_dims(points, (3,), "points")
        rotated = points @ self.rotation.transpose(-1, -2)
        return self.scale[..., None, None] * rotated + self.translation[..., None, :]

    def compose(self, other: Sim3) -> Sim3:
        """``self @ other``: first ``other`` (c -> b), then ``self`` (b -> a), giving c -> a."""
        rotation = self.rotation @ other.rotation
        translation = self.scale[..., None] * (self.rotation @ other.translation[..., None])[..., 0] + self.translation
        return Sim3(self.scale * other.scale, rotation, translation)

    def __matmul__(self, other: Sim3) -> Sim3:
        return self.compose(other)

    def inverse(self) -> Sim3:
        """``x = R^T (x' - t) / s``: scale ``1/s``, rotation ``R^T``, translation ``-R^T t / s``."""
        rt = self.rotation.transpose(-1, -2)
        inv_scale = 1.0 / self.scale
        translation = -inv_scale[..., None] * (rt @ self.translation[..., None])[..., 0]
        return Sim3(inv_scale, rt, translation)

    def to_matrix(self) -> torch.Tensor:
        """Homogeneous ``(..., 4, 4)`` with top-left block ``s R``."""
        top = torch.cat([self.scale[..., None, None] * self.rotation, self.translation[..., None]], dim=-1)
        bottom = torch.zeros_like(top[..., :1, :])
        bottom[..., 0, 3] = 1.0
        return torch.cat([top, bottom], dim=-2)

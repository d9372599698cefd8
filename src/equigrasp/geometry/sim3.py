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
        scale: ``(...)``, positive and finite. A Python number or a 0-dim tensor is broadcast to
            the batch shape (with the rotation's dtype and device).
        rotation: ``(..., 3, 3)``, a proper rotation: orthonormal (``|R^T R - I| <= tol``, tol
            ``1e-6`` in float64, ``~1e-3`` in float32) with ``det = +1``.
        translation: ``(..., 3)``.

    Rotation and translation share the batch shape ``(...)`` (use :meth:`identity` or broadcast
    before building).
    """

    scale: torch.Tensor
    rotation: torch.Tensor
    translation: torch.Tensor

    def __post_init__(self) -> None:
        check_last_dims(self.rotation, (3, 3), "rotation")
        check_last_dims(self.translation, (3,), "translation")
        batch = tuple(self.rotation.shape[:-2])
        scale = self.scale
        if not isinstance(scale, torch.Tensor) or scale.dim() == 0:
            scale = torch.as_tensor(scale, dtype=self.rotation.dtype, device=self.rotation.device).expand(batch)
            object.__setattr__(self, "scale", scale)
        if tuple(scale.shape) != batch or tuple(self.translation.shape[:-1]) != batch:
            raise InvalidInputError(
                f"Sim3 parts disagree on the batch shape: scale {tuple(scale.shape)}, rotation "
                f"{tuple(self.rotation.shape)}, translation {tuple(self.translation.shape)}; expected "
                f"(...), (..., 3, 3), (..., 3) with one (...) - broadcast them first (a scalar scale is broadcast)"
            )
        if not bool(torch.all(torch.isfinite(scale) & (scale > 0))):
            raise InvalidInputError(
                "Sim3 scale must be finite and > 0 everywhere; a reflection or collapse is not a similarity "
                "(put a mirror in no Sim3; use abs() or clamp_min on a learned scale)"
            )
        _check_proper_rotation(self.rotation)
    @classmethod
    def identity(
        cls, batch_shape: tuple[int, ...] = (), dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ) -> Sim3:
        """Identity transforms with batch shape ``batch_shape``."""
        like = {"dtype": dtype, "device": device}
        eye = torch.eye(3, **like).expand(*batch_shape, 3, 3).clone()
        return cls(torch.ones(batch_shape, **like), eye, torch.zeros(*batch_shape, 3, **like))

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


def _check_proper_rotation(R: torch.Tensor) -> None:
    """Raise :class:`InvalidInputError` unless every ``R (..., 3, 3)`` is orthonormal with det +1."""
    tol = max(1e-6, 1e4 * torch.finfo(R.dtype).eps)
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    error = (R.transpose(-1, -2) @ R - eye).abs().amax(dim=(-2, -1))
    if not bool(torch.all(error <= tol)):
        worst = float(error.nan_to_num(float("inf")).max())
        raise InvalidInputError(
            f"Sim3 rotation must be orthonormal: max |R^T R - I| = {worst:.3g} > {tol:.3g}; "
            "project it with equigrasp.geometry.project_to_so3 (and put any scale into `scale`)"
        )
    if not bool(torch.all(torch.linalg.det(R) > 0)):
        raise InvalidInputError(
            "Sim3 rotation has det -1 (a reflection), which is not a similarity of this kind; "
            "flip one axis of the frame or use equigrasp.geometry.project_to_so3"
        )

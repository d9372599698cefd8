"""`PointPatches`: one fixed cloud (an object's surface samples) cut into small patches, so that
hand-SDF queries at those points, for every grasp of a batch, skip far (patch, primitive) pairs
after one cheap test per pair instead of one per point.

Used by :meth:`equigrasp.hands.pose.HandPose.signed_distance` (``patches=``) for penetration
terms, where only points within ``max_distance`` (0 or a few mm) of the hand matter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.pointcloud import patch_indices

DEFAULT_PATCH_SIZE = 16


@dataclass(frozen=True)
class PointPatches:
    """Points (N, 3) grouped into C patches of at most P points.

    Attributes:
        points: (N, 3) the cloud, in the frame the queries use (the object frame).
        member: (C, P) long indices into ``points``; padding repeats a real member.
        patch_points: (C, P, 3) ``points[member]``.
        valid: (C, P) bool, False on padding.
        center: (C, 3) and radius: (C,) a ball holding each patch.
    """

    points: torch.Tensor
    member: torch.Tensor
    patch_points: torch.Tensor
    valid: torch.Tensor
    center: torch.Tensor
    radius: torch.Tensor

    @classmethod
    def build(cls, points: torch.Tensor, patch_size: int = DEFAULT_PATCH_SIZE) -> PointPatches:
        """Patches of ``points`` (N, 3), same dtype and device."""
        if not isinstance(points, torch.Tensor) or points.dim() != 2 or points.shape[-1] != 3 or len(points) == 0:
            raise InvalidInputError(f"PointPatches needs a non-empty (N, 3) tensor, got "
                                    f"{tuple(getattr(points, 'shape', ()))}")
        if not torch.isfinite(points).all():
            raise InvalidInputError("PointPatches: points contain NaN or inf; clean the cloud first")
        p = points.detach().double().cpu().numpy()
        groups = patch_indices(p, patch_size)
        width = max(len(g) for g in groups)
        member = np.stack([np.concatenate([g, np.repeat(g[:1], width - len(g))]) for g in groups])
        valid = np.arange(width)[None] < np.array([len(g) for g in groups])[:, None]
        center = np.stack([p[g].mean(0) for g in groups])
        radius = np.array([np.linalg.norm(p[g] - c, axis=1).max() for g, c in zip(groups, center)])
        like = {"dtype": points.dtype, "device": points.device}
        member = torch.as_tensor(member, device=points.device)
        return cls(points.detach(), member, points.detach()[member],
                   torch.as_tensor(valid, device=points.device), torch.as_tensor(center, **like),
                   torch.as_tensor(radius, **like))

    def __len__(self) -> int:
        return self.points.shape[0]

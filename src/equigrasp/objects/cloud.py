"""CloudObject: an object known only by an oriented point cloud (points + outward unit normals).

It answers the queries that the synthesis energy asks of an object (surface samples, centroid,
closest points with normals), so the optimiser can run on what a learned model sees: a cloud
from a depth camera or a scan, no mesh. Distances are to the tangent plane of the nearest cloud
point (point-to-plane), which is exact on flat patches and, on curved ones, errs by about
``spacing^2 / (8 r)`` (0.03 mm for 5 mm spacing on a 10 cm radius).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from equigrasp.errors import require
from equigrasp.geometry.so3 import require_generator

MIN_POINTS = 16
UNIT_TOLERANCE = 1e-3


class CloudObject:
    """An oriented point cloud as an object for :mod:`equigrasp.data.synthesis` (object frame, m).

    Args:
        cloud: (N, 6) points and outward unit normals, N >= 16, finite.
        name: an id for logs and grasps.
    """

    def __init__(self, cloud: torch.Tensor, name: str = "cloud"):
        require(isinstance(cloud, torch.Tensor) and cloud.is_floating_point() and cloud.ndim == 2
                and cloud.shape[1] == 6,
                f"CloudObject needs an (N, 6) float tensor of points and outward normals, got "
                f"{getattr(cloud, 'shape', type(cloud).__name__)}")
        require(cloud.shape[0] >= MIN_POINTS, f"CloudObject needs at least {MIN_POINTS} points, got {cloud.shape[0]}")
        require(bool(torch.isfinite(cloud).all()), "CloudObject: the cloud has NaN or infinite values")
        norms = cloud[:, 3:].norm(dim=1)
        require(bool(((norms - 1).abs() < UNIT_TOLERANCE).all()),
                "CloudObject: the normals (columns 3-5) must be unit vectors; normalise them")
        self.name = name
        self.points = cloud[:, :3].detach().double()
        self.normals = cloud[:, 3:].detach().double()
        self._tree = cKDTree(self.points.numpy())

    @property
    def centroid(self) -> np.ndarray:
        """(3,) mean of the points (m)."""
        return self.points.mean(0).numpy()

    def sample_surface(self, n: int, *, generator: torch.Generator,
                       dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
        """``n`` cloud points and their normals, drawn uniformly (with replacement past N)."""
        require(isinstance(n, int) and n >= 1, f"n must be a positive integer, got {n!r}")
        require_generator(generator, "CloudObject.sample_surface")
        total = self.points.shape[0]
        index = torch.randperm(total, generator=generator)[:n] if n <= total else \
            torch.randint(total, (n,), generator=generator)
        return self.points[index].to(dtype), self.normals[index].to(dtype)

    def _nearest(self, points: torch.Tensor) -> torch.Tensor:
        flat = points.detach().reshape(-1, 3).double().numpy()
        _, index = self._tree.query(flat)
        return torch.from_numpy(np.asarray(index, dtype=np.int64)).reshape(points.shape[:-1])

    def signed_distance(self, points: torch.Tensor) -> torch.Tensor:
        """(...) distance of ``points (..., 3)`` to the tangent plane of their nearest cloud point,
        negative on the inner side; differentiable in ``points`` (gradient: that normal)."""
        index = self._nearest(points)
        q, n = self.points[index].to(points), self.normals[index].to(points)
        return ((points - q) * n).sum(-1)

    def closest_points(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``points (..., 3)`` projected onto the tangent plane of their nearest cloud point
        (differentiable along the plane), and that point's outward normal (not differentiable)."""
        index = self._nearest(points)
        q, n = self.points[index].to(points), self.normals[index].to(points)
        closest = points - ((points - q) * n).sum(-1, keepdim=True) * n
        return closest, n

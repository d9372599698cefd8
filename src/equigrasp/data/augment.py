"""Per-item randomness of a grasp dataset: seeds, SIM(3) augmentation and partial views.

Everything here draws from an explicit generator; :func:`item_generator` derives one per
``(seed, epoch, index)`` so that an item is reproducible and differs across epochs.

Frames: the *object frame* is the frame of the object's mesh and of the stored grasps; the
*item frame* is where a dataset item lives after centring and augmentation,
``p_item = s R p_object + t`` (see :class:`Augmentation`).
"""

from __future__ import annotations

import dataclasses
import math
import zlib

import numpy as np
import torch

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.geometry.pointcloud import farthest_point_sampling
from equigrasp.geometry.so3 import random_rotation, require_generator
from equigrasp.objects.camera import DepthCamera, backproject, render_depth
from equigrasp.objects.model import ObjectModel

VIEW_DISTANCE = 3.0  # camera distance from the box centre, in bounding-sphere radii
VIEW_WIDTH, VIEW_HEIGHT, VIEW_FOV_Y_DEG = 160, 120, 45.0
VIEW_TRIES = 8


def stable_seed(*parts: int | str) -> int:
    """A 64-bit seed mixed from integers and strings, the same in every process and run.

    Strings enter through ``zlib.crc32`` (never Python's salted ``hash``); the mix is numpy's
    ``SeedSequence``. Integers must be >= 0."""
    words = []
    for part in parts:
        if isinstance(part, str):
            words.append(zlib.crc32(part.encode("utf-8")))
        else:
            require(isinstance(part, (int, np.integer)) and not isinstance(part, bool) and part >= 0,
                    f"seeds and epochs must be non-negative integers, got {part!r}")
            words.append(int(part))
    return int(np.random.SeedSequence(words).generate_state(1, np.uint64)[0])


def item_generator(seed: int, epoch: int, index: int) -> torch.Generator:
    """The CPU torch generator of dataset item ``index`` in ``epoch`` for dataset ``seed``."""
    return torch.Generator().manual_seed(stable_seed(seed, epoch, index))


@dataclasses.dataclass(frozen=True)
class Augmentation:
    """A random similarity applied to cloud, normals and grasp together, plus point jitter.

    Args:
        rotation: draw R Haar-uniformly from SO(3) (else R = I).
        scale_range: ``(lo, hi)`` with 0 < lo <= hi: draw s log-uniformly in it (else s = 1).
        jitter_std: standard deviation (m, item frame) of Gaussian noise added to each point
            after the transform; normals and grasp are not jittered.

    Scale is SIM(3) in the sense of :meth:`equigrasp.grasp.Grasp.transform`: the object and the
    hand root's *position* are scaled (``t_g -> s R t_g + t``), the hand itself is not, and the
    joints are unchanged. So a scaled grasp is the original grasp moved with the object, not a
    valid grasp of the scaled object; use scale for models (or pre-training stages) whose loss
    is built for that, e.g. GeoDexGrasp's disentangled SIM(3) pre-training.
    """

    rotation: bool = True
    scale_range: tuple[float, float] | None = None
    jitter_std: float = 0.0

    def __post_init__(self) -> None:
        if self.scale_range is not None:
            lo_hi = tuple(float(v) for v in self.scale_range)
            require(len(lo_hi) == 2 and 0 < lo_hi[0] <= lo_hi[1] and all(map(math.isfinite, lo_hi)),
                    f"scale_range must be (lo, hi) with 0 < lo <= hi, got {self.scale_range!r}; "
                    "e.g. (0.8, 1.25), or None for no scaling")
            object.__setattr__(self, "scale_range", lo_hi)
        require(math.isfinite(self.jitter_std) and self.jitter_std >= 0,
                f"jitter_std must be a finite number >= 0 (metres), got {self.jitter_std!r}")

    def sample(self, generator: torch.Generator) -> tuple[torch.Tensor, float]:
        """Draw ``(R (3, 3) float64, s)`` from ``generator`` (identity / 1 where disabled)."""
        require_generator(generator, "Augmentation.sample")
        rotation = (random_rotation(1, generator=generator, dtype=torch.float64)[0].cpu() if self.rotation
                    else torch.eye(3, dtype=torch.float64))
        scale = 1.0
        if self.scale_range is not None:
            lo, hi = self.scale_range
            u = float(torch.rand((), generator=generator, dtype=torch.float64, device=generator.device))
            scale = math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
        return rotation, scale

    def jitter(self, points: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """``points (N, 3)`` plus N(0, jitter_std^2) noise (unchanged when jitter_std is 0)."""
        if self.jitter_std == 0:
            return points
        noise = torch.randn(points.shape, generator=generator, dtype=points.dtype, device=generator.device)
        return points + self.jitter_std * noise.to(points.device)


def random_view_camera(obj: ObjectModel, generator: torch.Generator) -> DepthCamera:
    """The project's virtual camera at a uniformly random point of a sphere around ``obj``,
    looking at its bounding-box centre (object frame; radius ``VIEW_DISTANCE`` bounding radii)."""
    direction = torch.randn(3, generator=generator, dtype=torch.float64, device=generator.device).cpu().numpy()
    direction /= max(np.linalg.norm(direction), 1e-12)
    centre = obj.bounds.mean(axis=0)
    radius = 0.5 * float(np.linalg.norm(obj.extents))
    up = (0.0, 0.0, 1.0) if abs(direction[2]) < 0.95 else (0.0, 1.0, 0.0)
    return DepthCamera.look_at(centre + VIEW_DISTANCE * radius * direction, centre, up,
                               width=VIEW_WIDTH, height=VIEW_HEIGHT, fov_y_deg=VIEW_FOV_Y_DEG)


def resample(points: torch.Tensor, n: int, generator: torch.Generator) -> torch.Tensor:
    """Indices (n,) into ``points (M, 3)``: farthest-point sampling when M > n, all M points plus
    n - M drawn uniformly with replacement when M < n, all points when M == n."""
    m = len(points)
    require(m >= 1, "cannot resample an empty cloud")
    if m > n:
        return farthest_point_sampling(points, n, generator=generator)
    if m == n:
        return torch.arange(n)
    extra = torch.randint(m, (n - m,), generator=generator, device=generator.device).cpu()
    return torch.cat([torch.arange(m), extra])


def partial_view(obj: ObjectModel, n: int, generator: torch.Generator,
                 tries: int = VIEW_TRIES) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """What a depth camera at a random viewpoint sees of ``obj``, resampled to ``n`` points.

    The depth image is rendered with :func:`~equigrasp.objects.camera.render_depth` and
    back-projected; normals are those of each point's closest surface point (exact, outward).
    A view that sees nothing is replaced by another, up to ``tries`` views.

    Returns:
        points (n, 3) float32 and unit normals (n, 3) float32 in the object frame, and the
        camera position (3,) float32 in the object frame.
    """
    require_int(n, "num_points")
    for _ in range(tries):
        camera = random_view_camera(obj, generator)
        cloud = backproject(render_depth(obj, camera), camera)
        if len(cloud):
            break
    else:
        raise InvalidInputError(
            f"{obj.name}: none of {tries} random views sees the object (empty depth images); "
            "check that the mesh is closed and in metres, or use partial_view=False")
    cloud = cloud[resample(cloud, n, generator)]
    _, normals = obj.closest_points(cloud.double())
    normals = torch.nn.functional.normalize(normals, dim=-1)
    return cloud, normals.to(torch.float32), torch.from_numpy(camera.position).to(torch.float32)

"""Measure how equivariant a grasp generator is (EquiDexFlow reports this over 200 rotations).

Protocol, for a generator ``G``, an object cloud ``X`` (object frame) and ``n`` grasps:

1. ``g0 = G.sample(X, n, generator=seed s)``;
2. for k = 1..T, draw ``T_k`` (a random rotation, and optionally a translation and a scale,
   from a generator seeded with ``transform_seed``), move the cloud, ``X_k = T_k X`` (normals
   rotate), and sample with the same seed ``s``: ``g_k = G.sample(X_k, n, generator=seed s)``;
3. map ``g_k`` back into the object frame with ``T_k^-1`` (:meth:`Grasp.transform`: the root pose
   moves, joints do not) and compare it grasp by grasp with ``g0``:

   - rotation residual (deg): geodesic angle between the wrist rotations,
   - translation residual (m): distance between the root translations,
   - joint deviation (rad): mean absolute joint difference.

An exactly equivariant generator gives residuals at float precision. With a ``judge`` and the
object, the success rate of ``g0`` and of every mapped-back ``g_k`` on the original object is
measured too; ``success_change`` is the mean of the latter minus the former.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import torch

from equigrasp.errors import require, require_int
from equigrasp.eval.judge import as_outcome
from equigrasp.geometry.sim3 import Sim3
from equigrasp.geometry.so3 import geodesic_distance, random_rotation
from equigrasp.grasp import Grasp
from equigrasp.geometry.pointcloud import check_cloud


@dataclasses.dataclass(frozen=True)
class EquivarianceConfig:
    """Which transforms to apply.

    Attributes:
        transforms: T, the number of random transforms (EquiDexFlow uses 200).
        translation_std: std (m) of a Gaussian translation per axis; 0 for pure rotations.
        scale_range: (lo, hi): scales drawn log-uniformly in it; ``(1, 1)`` for SE(3).
        transform_seed: seed of the transform draws. sample_seed: seed of every sample call.
    """

    transforms: int = 200
    translation_std: float = 0.0
    scale_range: tuple[float, float] = (1.0, 1.0)
    transform_seed: int = 0
    sample_seed: int = 0

    def __post_init__(self) -> None:
        require_int(self.transforms, "transforms")
        require(self.translation_std >= 0, f"translation_std must be >= 0, got {self.translation_std}")
        lo, hi = self.scale_range
        require(0 < lo <= hi, f"scale_range must satisfy 0 < lo <= hi, got {self.scale_range}")


def random_transforms(config: EquivarianceConfig, dtype: torch.dtype = torch.float32) -> Sim3:
    """(T,) batch of Sim3 transforms drawn as ``config`` says, from ``config.transform_seed``."""
    g = torch.Generator().manual_seed(config.transform_seed)
    rotation = random_rotation(config.transforms, generator=g, dtype=torch.float64)
    translation = config.translation_std * torch.randn(config.transforms, 3, generator=g,
                                                       dtype=torch.float64)
    lo, hi = (math.log(v) for v in config.scale_range)
    scale = torch.exp(lo + (hi - lo) * torch.rand(config.transforms, generator=g, dtype=torch.float64))
    return Sim3(scale.to(dtype), rotation.to(dtype), translation.to(dtype))


def transform_cloud(cloud: torch.Tensor, transform: Sim3) -> torch.Tensor:
    """Cloud (N, 3) or (N, 6) moved by one (unbatched) transform; normals are rotated only."""
    moved = transform.apply(cloud[:, :3])
    if cloud.shape[1] == 6:
        moved = torch.cat([moved, cloud[:, 3:] @ transform.rotation.T], dim=1)
    return moved


def grasp_back(grasp: Grasp, transform: Sim3) -> Grasp:
    """Grasps found on the moved object, expressed in the original object frame."""
    inverse = transform.inverse()
    dtype = grasp.rotation.dtype
    return grasp.transform(inverse.rotation.to(dtype), inverse.translation.to(dtype),
                           inverse.scale.to(dtype))


def grasp_residuals(reference: Grasp, other: Grasp) -> dict[str, torch.Tensor]:
    """Per-grasp (B,) ``rotation_deg``, ``translation_m``, ``joint_rad`` between matched grasps."""
    require(len(reference) == len(other),
            f"the generator returned {len(other)} grasps for the moved cloud and "
            f"{len(reference)} for the original; it must return n grasps every time")
    rot = geodesic_distance(reference.rotation.double(), other.rotation.double())
    return {
        "rotation_deg": torch.rad2deg(rot),
        "translation_m": (reference.translation.double() - other.translation.double()).norm(dim=-1),
        "joint_rad": (reference.joints.double() - other.joints.double()).abs().mean(dim=-1),
    }


def _success_rate(judge, grasp: Grasp, obj) -> float:
    return float(as_outcome(judge(grasp, obj), len(grasp)).success.mean())


def measure_equivariance(generator, cloud: torch.Tensor, n: int,
                         config: EquivarianceConfig = EquivarianceConfig(), *,
                         judge=None, obj=None, progress=None) -> dict[str, Any]:
    """Residuals of ``generator`` (a GraspGenerator) under the transforms of ``config``.

    Args:
        generator: has ``sample(cloud, n, *, generator)``.
        cloud: (N, 3) or (N, 6) in the object frame.
        n: grasps per sample call.
        judge, obj: optional; with both, success rates are measured (module docstring).
        progress: optional callable advanced by one after each transform.

    Returns:
        ``rotation_deg``, ``translation_m``, ``joint_rad``: each ``{"mean", "max"}`` over all
        grasps and transforms; ``per_transform``: the same three as (T,) lists of means;
        ``config``; with a judge, ``success_rate`` (of g0), ``success_rate_transformed`` (mean
        over transforms) and ``success_change``.
    """
    check_cloud(cloud, "measure_equivariance")
    require_int(n, "n")
    require((judge is None) == (obj is None), "pass both judge and obj, or neither")
    transforms = random_transforms(config, cloud.dtype)
    seed = config.sample_seed
    base = generator.sample(cloud, n, generator=torch.Generator().manual_seed(seed))
    per: dict[str, list[torch.Tensor]] = {"rotation_deg": [], "translation_m": [], "joint_rad": []}
    rates = []
    for k in range(config.transforms):
        transform = Sim3(transforms.scale[k], transforms.rotation[k], transforms.translation[k])
        moved = generator.sample(transform_cloud(cloud, transform), n,
                                 generator=torch.Generator().manual_seed(seed))
        back = grasp_back(moved, transform)
        for name, value in grasp_residuals(base, back).items():
            per[name].append(value)
        if judge is not None:
            rates.append(_success_rate(judge, back, obj))
        if progress is not None:
            progress(1)
    result: dict[str, Any] = {"config": dataclasses.asdict(config)}
    for name, values in per.items():
        stacked = torch.stack(values)  # (T, n)
        result[name] = {"mean": float(stacked.mean()), "max": float(stacked.max())}
        result.setdefault("per_transform", {})[name] = stacked.mean(dim=1).tolist()
    if judge is not None:
        result["success_rate"] = _success_rate(judge, base, obj)
        result["success_rate_transformed"] = float(np.mean(rates))
        result["success_change"] = result["success_rate_transformed"] - result["success_rate"]
    return result

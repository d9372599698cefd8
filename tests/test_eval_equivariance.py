"""The equivariance measurement, on an exactly equivariant and a non-equivariant toy generator."""

from __future__ import annotations

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.eval.equivariance import (
    EquivarianceConfig,
    measure_equivariance,
    random_transforms,
)
from equigrasp.geometry.so3 import random_rotation
from equigrasp.grasp import Grasp

NAMES = ("j0", "j1", "j2")


def pca_frame(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Centroid (3,), a proper rotation F (3, 3) of principal axes, RMS radius; equivariant:
    axis signs are fixed by the third moment along each axis, which moves with the cloud."""
    centroid = points.mean(dim=0)
    x = points - centroid
    _, vectors = torch.linalg.eigh(x.T @ x)
    skew = ((x @ vectors) ** 3).sum(dim=0)
    vectors = vectors * torch.where(skew < 0, -1.0, 1.0).to(x)
    vectors[:, 2] = torch.linalg.cross(vectors[:, 0], vectors[:, 1])
    return centroid, vectors, x.norm(dim=1).pow(2).mean().sqrt()


class FrameGenerator:
    """Equivariant: grasps are fixed random offsets (drawn from the seed) in the cloud's PCA frame,
    the offset scaled with the cloud's size; joints come from the seed only."""

    def sample(self, cloud, n, *, generator):
        c, frame, radius = pca_frame(cloud[:, :3])
        rotation = random_rotation(n, generator=generator, dtype=cloud.dtype)
        offset = torch.randn(n, 3, generator=generator, dtype=cloud.dtype)
        joints = torch.rand(n, len(NAMES), generator=generator, dtype=cloud.dtype)
        return Grasp("toy", frame @ rotation, c + radius * offset @ frame.T, joints, NAMES)


class FixedGenerator(FrameGenerator):
    """Not equivariant: the same grasps in the world frame whatever the cloud's pose."""

    def sample(self, cloud, n, *, generator):
        rotation = random_rotation(n, generator=generator, dtype=cloud.dtype)
        offset = torch.randn(n, 3, generator=generator, dtype=cloud.dtype)
        joints = torch.rand(n, len(NAMES), generator=generator, dtype=cloud.dtype)
        return Grasp("toy", rotation, cloud[:, :3].mean(0) + 0.05 * offset, joints, NAMES)


class JointDrift(FrameGenerator):
    """Equivariant pose, but the joints depend on the cloud's absolute orientation."""

    def sample(self, cloud, n, *, generator):
        g = super().sample(cloud, n, generator=generator)
        joints = g.joints + 0.1 * cloud[:, 2].mean().abs() / cloud[:, :3].norm(dim=1).mean()
        return Grasp("toy", g.rotation, g.translation, joints, NAMES)


def ellipsoid_cloud(dtype=torch.float64) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    points = torch.randn(500, 3, generator=g, dtype=dtype) * torch.tensor([0.06, 0.03, 0.015], dtype=dtype)
    points[:, 0] += 0.5 * points[:, 0].abs()  # skewed: the PCA axis signs are well defined
    points[:, 1] += 0.5 * points[:, 1].abs()
    points[:, 2] += 0.5 * points[:, 2].abs()
    return points + torch.tensor([0.1, -0.2, 0.05], dtype=dtype)


@pytest.mark.parametrize("config", [
    EquivarianceConfig(transforms=20),
    EquivarianceConfig(transforms=20, translation_std=0.3, scale_range=(0.5, 2.0)),
])
def test_equivariant_generator_has_float_precision_residuals(config):
    result = measure_equivariance(FrameGenerator(), ellipsoid_cloud(), 8, config)
    assert result["rotation_deg"]["max"] < 1e-6
    assert result["translation_m"]["max"] < 1e-9
    assert result["joint_rad"]["max"] == 0.0
    assert len(result["per_transform"]["rotation_deg"]) == config.transforms


def test_equivariant_generator_in_float32_with_normals():
    cloud = ellipsoid_cloud(torch.float32)
    normals = torch.nn.functional.normalize(cloud - cloud.mean(0), dim=1)
    result = measure_equivariance(FrameGenerator(), torch.cat([cloud, normals], 1), 8,
                                  EquivarianceConfig(transforms=10, translation_std=0.1))
    assert result["rotation_deg"]["max"] < 2e-3  # float32: ~1e-7 rad
    assert result["translation_m"]["max"] < 1e-5


def test_non_equivariant_generators_show_large_residuals():
    config = EquivarianceConfig(transforms=20, translation_std=0.1)
    fixed = measure_equivariance(FixedGenerator(), ellipsoid_cloud(), 8, config)
    assert fixed["rotation_deg"]["mean"] > 60.0  # random rotations move fixed grasps ~126 deg
    assert fixed["translation_m"]["mean"] > 0.01
    drift = measure_equivariance(JointDrift(), ellipsoid_cloud(), 8, config)
    assert drift["rotation_deg"]["max"] < 1e-6 and drift["joint_rad"]["mean"] > 1e-3


def test_success_change_with_a_judge():
    # judge: success iff the wrist's x axis points along +x of the object (within 90 deg)
    def judge(grasp, obj):
        return (grasp.rotation[:, 0, 0] > 0).numpy()

    config = EquivarianceConfig(transforms=10)
    same = measure_equivariance(FrameGenerator(), ellipsoid_cloud(), 16, config, judge=judge, obj="o")
    assert same["success_change"] == pytest.approx(0.0, abs=1e-12)
    fixed = measure_equivariance(FixedGenerator(), ellipsoid_cloud(), 16, config, judge=judge, obj="o")
    assert 0.0 <= fixed["success_rate"] <= 1.0
    assert fixed["success_change"] == pytest.approx(fixed["success_rate_transformed"] - fixed["success_rate"])


def test_transforms_are_reproducible_and_checked():
    config = EquivarianceConfig(transforms=5, translation_std=0.1, scale_range=(0.5, 2.0))
    a, b = random_transforms(config), random_transforms(config)
    torch.testing.assert_close(a.rotation, b.rotation, rtol=0, atol=0)
    assert float(a.scale.min()) >= 0.5 and float(a.scale.max()) <= 2.0
    with pytest.raises(InvalidInputError, match="scale_range"):
        EquivarianceConfig(scale_range=(2.0, 1.0))
    with pytest.raises(InvalidInputError, match="judge and obj"):
        measure_equivariance(FrameGenerator(), ellipsoid_cloud(), 2, config, judge=lambda g, o: [])

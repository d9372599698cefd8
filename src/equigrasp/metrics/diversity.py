"""Diversity of a set of grasps of one object.

Three figures, each of a set of B grasps (usually an object's successful grasps):

- **joint std** (rad): the standard deviation of each joint angle over the set (population
  std, ddof = 0), averaged over the K joints (as DexGraspNet / DGA report it);
- **rotation diversity** (deg): the mean geodesic angle between the wrist rotations of all
  distinct pairs, ``2 / (B (B - 1)) sum_{i<j} angle(R_i^T R_j)``. It is bi-invariant (moving
  the object or the hand frame by any rotation leaves it unchanged), 0 for identical
  rotations and about 126.4 deg for Haar-uniform rotations;
- **PCA explained variance** (DexGraspBench ``get_diversity``): PCA of the vectors
  ``[translation (m), rotation vector (rad), joints (rad)]`` (centred, not standardised), and
  the cumulative explained-variance ratios of the first 1..5 components. Lower values mean the
  variance is spread over more directions, i.e. a more diverse set.

A single grasp has no spread: its std and rotation diversity are 0. An empty set (an object
without a successful grasp) has none defined: NaN (``-`` in reports, left out of means). The
PCA ratios are NaN for fewer than two grasps or a set without variance.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from equigrasp.errors import require
from equigrasp.geometry.so3 import geodesic_distance
from equigrasp.geometry.so3 import log as so3_log
from equigrasp.grasp import Grasp

PCA_COMPONENTS = 5
UNIFORM_MEAN_ANGLE_DEG = math.degrees(math.pi / 2 + 2 / math.pi)  # E[angle] under Haar, 126.48 deg


def joint_std(joints: torch.Tensor) -> float:
    """Mean over joints of the per-joint population std (rad). ``joints``: (B, K)."""
    require(joints.ndim == 2, f"joints must be (B, K), got {tuple(joints.shape)}")
    if joints.shape[0] == 0:
        return math.nan
    if joints.shape[0] < 2 or joints.shape[1] == 0:
        return 0.0
    return float(joints.double().std(dim=0, correction=0).mean())


def rotation_diversity_deg(rotation: torch.Tensor, *, chunk: int = 512) -> float:
    """Mean pairwise geodesic angle (deg) over the distinct pairs of ``rotation`` (B, 3, 3)."""
    require(rotation.ndim == 3 and rotation.shape[1:] == (3, 3),
            f"rotation must be (B, 3, 3), got {tuple(rotation.shape)}")
    b = rotation.shape[0]
    if b == 0:
        return math.nan
    if b < 2:
        return 0.0
    r = rotation.double()
    total = 0.0
    for start in range(0, b, chunk):  # rows in chunks: memory O(chunk * B)
        block = r[start:start + chunk]
        angles = geodesic_distance(block[:, None], r[None])  # (c, B)
        total += float(angles.sum())
    return math.degrees(total / (b * (b - 1)))  # the diagonal is 0; each pair counted twice


def pose_features(grasp: Grasp) -> torch.Tensor:
    """(B, 6 + K) float64 ``[translation (m), rotation vector (rad), joints]`` (DexGraspBench)."""
    return torch.cat([grasp.translation.double(), so3_log(grasp.rotation.double()),
                      grasp.joints.double()], dim=-1)


def pca_explained_variance(features: torch.Tensor, components: int = PCA_COMPONENTS) -> list[float]:
    """Cumulative explained-variance ratios of the first ``components`` principal components.

    Args:
        features: (B, D) rows to analyse (centred here, not standardised).

    Returns:
        ``components`` values in [0, 1], non-decreasing; ratios past rank D are 1.0; NaN for
        B < 2 or a set without variance.
    """
    require(features.ndim == 2, f"features must be (B, D), got {tuple(features.shape)}")
    x = features.double().numpy()
    if x.shape[0] < 2:
        return [math.nan] * components
    centred = x - x.mean(axis=0)
    if np.abs(centred).max() <= 1e-12 * max(1.0, np.abs(x).max()):  # rounding only: no variance
        return [math.nan] * components
    variance = np.linalg.svd(centred, compute_uv=False) ** 2
    total = variance.sum()
    cumulative = np.cumsum(variance) / total
    padded = np.concatenate([cumulative, np.ones(max(0, components - len(cumulative)))])
    return [float(min(v, 1.0)) for v in padded[:components]]


def diversity(grasp: Grasp) -> dict[str, float | list[float]]:
    """All three figures of a set: ``joint_std_rad``, ``rotation_diversity_deg``, ``pca_cumulative``."""
    return {
        "joint_std_rad": joint_std(grasp.joints),
        "rotation_diversity_deg": rotation_diversity_deg(grasp.rotation),
        "pca_cumulative": pca_explained_variance(pose_features(grasp)),
    }

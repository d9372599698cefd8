"""Pose distance, coverage and the exact earth mover's distance between grasp sets."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.eval.distribution import (
    PoseDistance,
    coverage,
    earth_movers_distance,
    pose_distance_matrix,
    transport_plan,
)
from equigrasp.geometry.so3 import exp as so3_exp
from equigrasp.geometry.so3 import random_rotation
from equigrasp.grasp import Grasp

NAMES = ("a", "b", "c", "d")


def grasps(rotation, translation, joints) -> Grasp:
    return Grasp("toy", rotation, translation, joints, NAMES)


def random_set(b: int, seed: int) -> Grasp:
    g = torch.Generator().manual_seed(seed)
    return grasps(random_rotation(b, generator=g, dtype=torch.float64),
                  0.05 * torch.randn(b, 3, generator=g, dtype=torch.float64),
                  torch.rand(b, 4, generator=g, dtype=torch.float64))


def test_pose_distance_by_hand():
    eye = torch.eye(3, dtype=torch.float64)[None]
    turned = so3_exp(torch.tensor([[0.0, 0.0, math.radians(10.0)]], dtype=torch.float64))
    a = grasps(eye, torch.zeros(1, 3, dtype=torch.float64), torch.zeros(1, 4, dtype=torch.float64))
    b = grasps(turned, torch.tensor([[0.03, 0.04, 0.0]], dtype=torch.float64),
               torch.tensor([[0.2, 0.2, 0.2, 0.2]], dtype=torch.float64))
    config = PoseDistance(translation_scale=0.05, rotation_scale=math.radians(20), joint_scale=0.4)
    # 0.05 m / 0.05 + 10 deg / 20 deg + RMS 0.2 rad / 0.4
    assert float(pose_distance_matrix(a, b, config)[0, 0]) == pytest.approx(1.0 + 0.5 + 0.5, abs=1e-9)
    assert float(pose_distance_matrix(b, b, config)[0, 0]) == pytest.approx(0.0, abs=1e-6)


def brute_force_emd(cost: np.ndarray) -> float:
    n = len(cost)
    return min(cost[range(n), perm].sum() for perm in itertools.permutations(range(n))) / n


def test_emd_matches_brute_force_for_five():
    a, b = random_set(5, 0), random_set(5, 1)
    config = PoseDistance()
    cost = pose_distance_matrix(a, b, config).numpy()
    result = earth_movers_distance(a, b, config)
    assert result["emd"] == pytest.approx(brute_force_emd(cost), rel=1e-12)
    assert earth_movers_distance(a, a, config)["emd"] == pytest.approx(0.0, abs=1e-6)


def test_emd_unequal_sizes_equals_replicated_assignment():
    # uniform 1/3 vs 1/6 masses: the same measures as 6 vs 6 points with the 3 repeated twice
    a, b = random_set(3, 2), random_set(6, 3)
    cost = pose_distance_matrix(a, b).numpy()
    result = earth_movers_distance(a, b)
    assert result["emd"] == pytest.approx(brute_force_emd(np.repeat(cost, 2, axis=0)), rel=1e-9)
    plan = transport_plan(cost)
    np.testing.assert_allclose(plan.sum(axis=1), np.full(3, 1 / 3), atol=1e-12)
    np.testing.assert_allclose(plan.sum(axis=0), np.full(6, 1 / 6), atol=1e-12)


def test_emd_terms_are_in_their_units():
    a = random_set(4, 4)
    shifted = grasps(a.rotation, a.translation + torch.tensor([0.01, 0.0, 0.0], dtype=torch.float64),
                     a.joints)
    result = earth_movers_distance(a, shifted, PoseDistance(translation_scale=0.01))
    assert result["translation_m"] == pytest.approx(0.01, abs=1e-12)
    assert result["rotation_deg"] == pytest.approx(0.0, abs=1e-5)
    assert result["emd"] == pytest.approx(1.0, abs=1e-6)


def test_coverage_edge_cases():
    ref = random_set(6, 5)
    assert coverage(ref, ref) == 1.0  # every reference grasp is generated exactly
    assert coverage(ref[:0], ref) == 0.0  # nothing generated
    far = grasps(ref.rotation, ref.translation + 10.0, ref.joints)
    assert coverage(far, ref) == 0.0
    assert coverage(ref[:3], ref, PoseDistance(coverage_threshold=1e-9)) == pytest.approx(0.5)
    # the threshold is inclusive: one grasp exactly 1 cm away at scale 1 cm and threshold 1
    one = ref[:1]
    moved = grasps(one.rotation, one.translation + torch.tensor([0.01, 0, 0], dtype=torch.float64),
                   one.joints)
    assert coverage(moved, one, PoseDistance(translation_scale=0.01, coverage_threshold=1.0 + 1e-9)) == 1.0
    assert coverage(moved, one, PoseDistance(translation_scale=0.01, coverage_threshold=0.99)) == 0.0
    with pytest.raises(InvalidInputError, match="reference"):
        coverage(ref, ref[:0])


def test_bad_settings_and_mixed_hands():
    with pytest.raises(InvalidInputError, match="translation_scale"):
        PoseDistance(translation_scale=0.0)
    a = random_set(2, 6)
    other = Grasp("other", a.rotation, a.translation, a.joints, NAMES)
    with pytest.raises(InvalidInputError, match="hands"):
        pose_distance_matrix(a, other)

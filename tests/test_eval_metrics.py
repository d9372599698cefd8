"""Metric values against hand-computed tiny examples."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import trimesh

from equigrasp.metrics.contact import (
    contact_counts,
    contact_summary,
    finger_groups,
    penetration_depth,
)
from equigrasp.metrics.diversity import (
    UNIFORM_MEAN_ANGLE_DEG,
    diversity,
    joint_std,
    pca_explained_variance,
    rotation_diversity_deg,
)
from equigrasp.eval.judge import JudgeOutcome, as_outcome, merge_outcomes, success_rates
from equigrasp.geometry.so3 import exp as so3_exp
from equigrasp.geometry.so3 import random_rotation
from equigrasp.grasp import Grasp
from equigrasp.objects import ObjectModel


def rz(deg: float) -> torch.Tensor:
    return so3_exp(torch.tensor([0.0, 0.0, math.radians(deg)], dtype=torch.float64))


def test_success_and_direction_rates():
    direction = np.array([[1, 1, 1, 1, 1, 1], [1, 0, 1, 1, 1, 1], [0, 0, 1, 1, 1, 1], [1, 1, 1, 1, 1, 1]])
    outcome = JudgeOutcome(direction.all(axis=1), direction_success=direction)
    rates = success_rates(outcome)
    assert rates["success_rate"] == 0.5
    assert rates["direction_rates"] == {"+x": 0.75, "-x": 0.5, "+y": 1.0, "-y": 1.0, "+z": 1.0, "-z": 1.0}
    assert success_rates(as_outcome([True, False, False], 3))["success_rate"] == pytest.approx(1 / 3)
    merged = merge_outcomes([outcome, outcome])
    assert len(merged.success) == 8 and merged.direction_success.shape == (8, 6)
    with pytest.raises(ValueError, match="expected"):
        JudgeOutcome([True], direction_success=np.ones((1, 5)))
    with pytest.raises(ValueError, match="verdicts"):
        as_outcome([True, True], 3)


def test_joint_std_by_hand():
    joints = torch.tensor([[0.0, 1.0], [2.0, 1.0]])  # stds 1.0 and 0.0
    assert joint_std(joints) == pytest.approx(0.5)
    assert joint_std(joints[:1]) == 0.0
    assert math.isnan(joint_std(joints[:0])) and math.isnan(rotation_diversity_deg(torch.zeros(0, 3, 3)))


def test_rotation_diversity_by_hand():
    rotations = torch.stack([rz(0), rz(30), rz(90)])  # pair angles 30, 90, 60 -> mean 60
    assert rotation_diversity_deg(rotations) == pytest.approx(60.0, abs=1e-9)
    assert rotation_diversity_deg(rotations, chunk=1) == pytest.approx(60.0, abs=1e-9)
    # bi-invariant: a common left and right rotation changes nothing
    a, b = random_rotation(2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert rotation_diversity_deg(a @ rotations @ b) == pytest.approx(60.0, abs=1e-7)
    uniform = random_rotation(600, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    assert rotation_diversity_deg(uniform) == pytest.approx(UNIFORM_MEAN_ANGLE_DEG, abs=2.0)


def test_pca_explained_variance_by_hand():
    # points on a line in 2D: one component explains everything
    line = torch.tensor([[0.0, 0.0], [1.0, 2.0], [2.0, 4.0], [3.0, 6.0]])
    assert pca_explained_variance(line, 3) == pytest.approx([1.0, 1.0, 1.0])
    # variances 4 and 1 along orthogonal axes: ratios 0.8 then 1.0
    box = torch.tensor([[2.0, 1.0], [-2.0, 1.0], [2.0, -1.0], [-2.0, -1.0]])
    assert pca_explained_variance(box, 2) == pytest.approx([0.8, 1.0])
    assert all(math.isnan(v) for v in pca_explained_variance(box[:1]))


def test_diversity_of_identical_grasps_is_zero():
    b = 6
    rotation = random_rotation(1, generator=torch.Generator().manual_seed(2)).expand(b, 3, 3)
    same = Grasp("toy", rotation.clone(), torch.ones(b, 3), torch.full((b, 3), 0.3), ("a", "b", "c"))
    result = diversity(same)
    assert result["joint_std_rad"] == pytest.approx(0.0, abs=1e-12)
    assert result["rotation_diversity_deg"] == pytest.approx(0.0, abs=0.05)  # float32 acos-free
    assert all(math.isnan(v) for v in result["pca_cumulative"])


# ------------------------------------------------------------------ geometry with a toy hand
class PointHand:
    """A 'hand' whose surface points and contact candidates are fixed offsets from its root.

    Links: 0 root/palm, 1 finger "one" (child of 0), 2 finger "two" (child of 0)."""

    def __init__(self, surface_offsets, contact_offsets, contact_links):
        self.surface = torch.tensor(surface_offsets, dtype=torch.float64)
        self.contacts = torch.tensor(contact_offsets, dtype=torch.float64)
        self.contact_link_index = torch.tensor(contact_links)
        self.link_parents = (-1, 0, 0)
        self.fingertip_names = ("one", "two")
        self.spec = SimpleNamespace(fingertips=(SimpleNamespace(link="l1"), SimpleNamespace(link="l2")))

    def link_index(self, name):
        return {"root": 0, "l1": 1, "l2": 2}[name]

    def surface_points(self, rotation, translation, joints):
        return translation[:, None].double() + self.surface @ rotation.double().transpose(1, 2)

    def contact_candidates(self, rotation, translation, joints):
        p = translation[:, None].double() + self.contacts @ rotation.double().transpose(1, 2)
        return p, torch.zeros_like(p)


@pytest.fixture(scope="module")
def cube() -> ObjectModel:
    return ObjectModel("toy/cube", trimesh.creation.box(extents=(0.1, 0.1, 0.1)))  # faces at +-0.05


def posed(translations) -> Grasp:
    t = torch.tensor(translations, dtype=torch.float32)
    return Grasp("toy", torch.eye(3).expand(len(t), 3, 3).clone(), t, torch.zeros(len(t), 0), ())


def test_penetration_depth_by_hand(cube):
    hand = PointHand([[0.0, 0.0, 0.0], [0.0, 0.0, -0.01]], [[0, 0, 0]], [0])
    # root 3 mm inside the +x face (other point 13 mm below: still 3 mm from that face), then
    # a root outside with the second point 7 mm inside the top face, then far away
    grasps = posed([[0.047, 0.0, 0.0], [0.0, 0.0, 0.057], [0.2, 0.0, 0.0]])
    depth = penetration_depth(hand, cube, grasps, chunk=2)
    np.testing.assert_allclose(depth.numpy(), [0.003, 0.003, 0.0], atol=1e-7)


def test_contact_counts_per_finger(cube):
    # candidates: palm at the root, finger one 4 mm further out in +x, finger two 20 mm out
    hand = PointHand([[0, 0, 0]], [[0, 0, 0], [0.004, 0, 0], [0.02, 0, 0]], [0, 1, 2])
    names, group = finger_groups(hand)
    assert names == ("one", "two", "palm") and group.tolist() == [2, 0, 1]
    grasps = posed([[0.052, 0.0, 0.0], [-0.2, 0.0, 0.0]])  # 2, 6, 22 mm off the +x face; far
    names, counts = contact_counts(hand, cube, grasps)
    assert counts.tolist() == [[0, 0, 1], [0, 0, 0]]
    summary = contact_summary(names, counts)
    assert summary["contacts_per_grasp"] == 0.5 and summary["fingers_in_contact"] == 0.0
    assert summary["palm_in_contact_rate"] == 0.5
    names, counts = contact_counts(hand, cube, grasps, threshold=0.0065)
    assert counts.tolist() == [[1, 0, 1], [0, 0, 0]]
    assert contact_summary(names, counts)["fingers_in_contact"] == 0.5


def test_finger_groups_of_the_shadow_hand():
    from equigrasp.hands import get_hand

    hand = get_hand("shadow")
    names, group = finger_groups(hand)
    assert names == ("index", "middle", "ring", "little", "thumb", "palm")
    links = [hand.link_names[i] for i in hand.contact_link_index.tolist()]
    for link, g in zip(links, group.tolist()):
        expected = {"ff": 0, "mf": 1, "rf": 2, "lf": 3, "th": 4}.get(link.split(":")[1][:2], 5)
        assert g == expected, link


def test_q1_of_the_hand_contacts(cube):
    from equigrasp.metrics.forces import hand_q1
    from equigrasp.physics.q1 import q1_epsilon

    # palm candidate 2 mm off the -y face, finger one on the +x face, finger two on the -x face
    hand = PointHand([[0, 0, 0]], [[0.0, -0.052, 0.0], [0.051, 0.0, 0.01], [-0.053, 0.0, -0.01]], [0, 1, 2])
    grasps = posed([[0.0, 0.0, 0.0], [0.0, 0.5, 0.0]])  # the second touches nothing
    q1 = hand_q1(hand, cube, grasps, friction=0.6)
    points = torch.tensor([[[0.05, 0.0, 0.01], [-0.05, 0.0, -0.01], [0.0, -0.05, 0.0]]], dtype=torch.float64)
    inward = torch.tensor([[[-1.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]]], dtype=torch.float64)
    scale = math.sqrt(3) * 0.05  # farthest vertex from the centroid
    expected = q1_epsilon(points, inward, 0.6, center=np.zeros(3), torque_length=scale)[0]
    assert expected > 0.0
    assert q1[0] == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert q1[1] == 0.0


def test_predicted_force_checks_by_hand(cube):
    from equigrasp.metrics.forces import predicted_force_checks

    contacts = torch.tensor([[[0.05, 0, 0], [-0.05, 0, 0]]])
    outward = torch.tensor([[[1.0, 0, 0], [-1.0, 0, 0]]])
    # squeeze 2 N from both sides with 1 N tangential (inside a 0.6 cone), then a 1.5 N tangential
    forces = torch.tensor([[[-2.0, 1.0, 0.0], [2.0, -1.0, 0.0]], [[-2.0, 1.5, 0.0], [2.0, -1.5, 0.0]]])
    grasps = Grasp("toy", torch.eye(3).expand(2, 3, 3).clone(), torch.zeros(2, 3), torch.zeros(2, 0), (),
                   contacts=contacts.expand(2, -1, -1).clone(), normals=outward.expand(2, -1, -1).clone(),
                   forces=forces)
    violation, residual = predicted_force_checks(grasps, cube, friction=0.6, density=400.0)
    np.testing.assert_allclose(violation, [0.0, 1.0])
    # net force 0; torque of each pair: x cross f = (0, 0, 0.05 * 1) twice -> 0.1 (0.15) N m;
    # gravity 0.4 kg * 9.81 along -z
    weight = 0.4 * 9.81
    np.testing.assert_allclose(residual, [math.hypot(weight, 0.1), math.hypot(weight, 0.15)], rtol=1e-5)

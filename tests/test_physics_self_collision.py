"""Self-penetration (primitive samples, DexGraspNet keypoints) and joint-limit violation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.primitives import primitive_sdf
from equigrasp.hands import get_hand, hand_names
from equigrasp.physics import (
    SelfCollisionPoints,
    joint_limit_energy,
    joint_limit_violation,
    keypoint_self_penetration,
    self_penetration_depth,
    self_penetration_energy,
    self_penetration_max,
)
from extras import needs_hand

F64 = torch.float64


def pose_of(hand, q):
    b = len(q)
    return hand.pose(torch.eye(3, dtype=F64).expand(b, 3, 3), torch.zeros(b, 3, dtype=F64), q)


@pytest.fixture(scope="module")
def shadow():
    return get_hand("shadow")


@pytest.fixture(scope="module")
def dense_shadow_samples(shadow):
    return SelfCollisionPoints.for_hand(shadow, spacing=0.0025, max_per_primitive=1024)


@pytest.mark.parametrize("name", hand_names())
def test_open_pose_has_no_self_penetration(name):
    hand = get_hand(name)
    samples = SelfCollisionPoints.for_hand(hand)
    links = samples.link
    pairs = {frozenset(p) for p in hand.self_collision_link_index.tolist()}
    expected = np.array([[frozenset((int(a), int(b))) in pairs for b in links] for a in links])
    assert np.array_equal(samples.may_collide, expected)
    pose = pose_of(hand, hand.canonical_open_pose().double()[None])
    assert float(self_penetration_max(pose, samples)) == 0.0


def _posed_primitive_samples(pose, s, primitive):
    """(B, n, 3) the samples of one primitive in the object frame."""
    T = pose.links[:, int(s.link[primitive])]
    return torch.as_tensor(s.primitive_points(primitive)) @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]


def _pair_depth(pose, prims, s, sample_prim, dist_prim):
    """(B,) largest depth of primitive ``sample_prim``'s samples inside primitive ``dist_prim``."""
    x = _posed_primitive_samples(pose, s, sample_prim)
    T = prims[:, dist_prim]
    local = (x - T[:, None, :3, 3]) @ T[:, :3, :3]
    size = torch.as_tensor(s.size[dist_prim])
    return torch.relu(-primitive_sdf(s.kind[dist_prim], size, local)).amax(-1)


def _segment_distance(a0, a1, b0, b1, iters=80):
    """Exact distance between segments (batched (..., 3)) by ternary search of a convex function."""
    def point_segment(p):
        ab = b1 - b0
        s = (((p - b0) * ab).sum(-1) / (ab * ab).sum(-1)).clamp(0, 1)
        return (p - b0 - s[..., None] * ab).norm(dim=-1)

    lo, hi = torch.zeros(a0.shape[:-1], dtype=F64), torch.ones(a0.shape[:-1], dtype=F64)
    for _ in range(iters):
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        f1 = point_segment(a0 + m1[..., None] * (a1 - a0))
        f2 = point_segment(a0 + m2[..., None] * (a1 - a0))
        lo, hi = torch.where(f1 < f2, lo, m1), torch.where(f1 < f2, m2, hi)
    return point_segment(a0 + (0.5 * (lo + hi))[..., None] * (a1 - a0))


@pytest.fixture(scope="module")
def random_shadow_joints(shadow):
    g = torch.Generator().manual_seed(0)
    lo, hi = shadow.joint_limits.double().T
    return lo + torch.rand(48, shadow.dof, generator=g, dtype=F64) * (hi - lo)


@pytest.fixture(scope="module")
def random_shadow_poses(shadow, random_shadow_joints):
    return pose_of(shadow, random_shadow_joints)


def test_capsule_pairs_match_analytic_overlap(shadow, dense_shadow_samples, random_shadow_joints,
                                              random_shadow_poses):
    """Per capsule pair: depth == r_a + r_b - |seg_a - seg_b| for shallow overlaps, 0 apart, bounded always."""
    s, pose = dense_shadow_samples, random_shadow_poses
    prims = pose.primitive_poses()
    capsules = [k for k, kind in enumerate(s.kind) if kind == "capsule" and s.link[k] != 0]  # 0: fitted forearm
    shallow = separated = 0
    for i, ka in enumerate(capsules):
        for kb in capsules[i + 1:]:
            if not s.may_collide[ka, kb]:
                continue
            ends = []
            for k in (ka, kb):
                axis = prims[:, k, :3, 2] * float(s.size[k, 1])
                ends += [prims[:, k, :3, 3] - axis, prims[:, k, :3, 3] + axis]
            ra, rb = float(s.size[ka, 0]), float(s.size[kb, 0])
            overlap = ra + rb - _segment_distance(*ends)
            close = overlap > -0.003  # the rest are far apart (their depth is checked by the dense test)
            if not bool(close.any()):
                continue
            overlap = overlap[close]
            sub = pose_of(shadow, random_shadow_joints[close])
            sampled = torch.maximum(_pair_depth(sub, prims[close], s, ka, kb),
                                    _pair_depth(sub, prims[close], s, kb, ka))
            apart = overlap < 0
            assert torch.all(sampled[apart] == 0)
            near = (overlap > 0) & (overlap < min(ra, rb))  # axes farther apart than the larger radius
            assert torch.allclose(sampled[near], overlap[near], atol=6e-4)  # 2.5 mm spacing: up to spacing^2 / (2 r)
            bound = torch.clamp(overlap, max=max(ra, rb))  # never more than the overlap or the larger radius
            assert torch.all(sampled <= bound.clamp_min(0) + 1e-9)
            shallow += int(near.sum())
            separated += int(apart.sum())
    assert shallow >= 20 and separated >= 5


def test_depth_matches_dense_reference_without_culling(shadow, random_shadow_poses):
    """The culled, scattered term == min over every collidable primitive of the exact SDF, by brute force."""
    s = SelfCollisionPoints.for_hand(shadow, spacing=0.008)
    pose = random_shadow_poses
    prims = pose.primitive_poses()
    columns = []
    for k in range(len(s.kind)):  # every sample point of primitive k against every primitive
        x = _posed_primitive_samples(pose, s, k)
        best = torch.full(x.shape[:2], torch.inf, dtype=F64)
        for g in np.flatnonzero(s.may_collide[:, k]):
            local = (x - prims[:, g, None, :3, 3]) @ prims[:, g, :3, :3]
            best = torch.minimum(best, primitive_sdf(s.kind[g], torch.as_tensor(s.size[g]), local))
        columns.append(torch.relu(-best))
    reference = torch.cat(columns, dim=1)
    depth = self_penetration_depth(pose, s)
    assert depth.shape == (48, s.num_points)
    assert torch.allclose(depth, reference, atol=1e-12)
    assert float(reference.max()) > 0.005
    assert torch.allclose(self_penetration_energy(pose, s), reference.sum(-1), atol=1e-10)


def test_self_penetration_gradient_matches_finite_differences(shadow):
    samples = SelfCollisionPoints.for_hand(shadow, spacing=0.006)
    q0 = torch.zeros(1, shadow.dof, dtype=F64)
    i, j = shadow.joint_names.index("robot0:FFJ3"), shadow.joint_names.index("robot0:MFJ3")

    def energy(ab):
        q = q0.clone()
        q[0, i], q[0, j] = ab[0], ab[1]
        return self_penetration_energy(pose_of(shadow, q), samples)

    ab = torch.tensor([-0.30, 0.30], dtype=F64, requires_grad=True)  # index and middle pressed together
    assert float(energy(ab).detach()) > 0.01
    assert torch.autograd.gradcheck(energy, (ab,), eps=1e-6, atol=1e-5)


def test_keypoint_self_penetration_matches_dexgraspnet_loop():
    g = torch.Generator().manual_seed(1)
    k = 0.03 * torch.rand(2, 9, 3, generator=g, dtype=F64)
    k[:, 8] = k[:, 0]  # a duplicate keypoint: DexGraspNet skips pairs closer than 1e-6
    ref = torch.zeros(2, dtype=F64)
    for b in range(2):
        for i in range(9):
            for j in range(9):
                d = float((k[b, i] - k[b, j]).norm())
                ref[b] += 0.0 if d < 1e-6 else max(0.02 - d, 0.0)
    assert torch.allclose(keypoint_self_penetration(k), ref, atol=1e-12)
    x = k.clone().requires_grad_()
    assert torch.autograd.gradcheck(keypoint_self_penetration, (x,))


def test_joint_limit_violation():
    limits = torch.tensor([[-1.0, 1.0], [0.0, 0.5], [0.2, 0.2]], dtype=F64)
    q = torch.tensor([[0.0, 0.25, 0.2], [1.5, -0.1, 0.3], [-2.0, 0.7, 0.0]], dtype=F64)
    expected = torch.tensor([[0.0, 0.0, 0.0], [0.5, 0.1, 0.1], [1.0, 0.2, 0.2]], dtype=F64)
    assert torch.allclose(joint_limit_violation(q, limits), expected, atol=1e-15)
    assert torch.allclose(joint_limit_energy(q, limits), expected.sum(-1), atol=1e-15)
    x = (q + 0.01).requires_grad_()
    assert torch.autograd.gradcheck(lambda v: joint_limit_energy(v, limits), (x,))
    with pytest.raises(InvalidInputError, match="limits"):
        joint_limit_violation(q, limits[:2])
    with pytest.raises(InvalidInputError, match="lower <= upper"):
        joint_limit_violation(q, limits.flip(1))


@needs_hand("panda")
def test_samples_for_another_hand_are_rejected(shadow):
    samples = SelfCollisionPoints.for_hand(get_hand("panda"))
    with pytest.raises(InvalidInputError, match="for_hand"):
        self_penetration_depth(pose_of(shadow, torch.zeros(1, shadow.dof, dtype=F64)), samples)

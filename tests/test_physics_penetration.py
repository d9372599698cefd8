"""Hand-object penetration both ways, and the DexGraspAnything depth metric, against analytic references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh

from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand
from equigrasp.objects import ObjectModel
from equigrasp.physics import (
    hand_in_object_depth,
    hand_in_object_energy,
    nearest_object_points,
    normal_signed_distance,
    object_in_hand_depth,
    object_in_hand_energy,
    penetration_depth,
    penetration_depth_sdf,
)

F64 = torch.float64


class AnalyticSphere:
    """Exact sphere SDF (negative inside), the duck-typed object the physics terms accept."""

    def __init__(self, center, radius):
        self.center = torch.as_tensor(center, dtype=F64)
        self.radius = radius

    def signed_distance(self, points):
        return (points - self.center.to(points.dtype)).norm(dim=-1) - self.radius


def sphere_grid(center, radius, n_lat=121, n_lon=240):
    """(N, 3) points on a sphere on a latitude/longitude grid that includes both poles along y."""
    lat = torch.linspace(0, math.pi, n_lat, dtype=F64)
    lon = torch.linspace(0, 2 * math.pi, n_lon + 1, dtype=F64)[:-1]
    la, lo = torch.meshgrid(lat, lon, indexing="ij")
    unit = torch.stack([torch.sin(la) * torch.cos(lo), torch.cos(la), torch.sin(la) * torch.sin(lo)], -1)
    return torch.as_tensor(center, dtype=F64) + radius * unit.reshape(-1, 3)


@pytest.fixture(scope="module")
def shadow():
    return get_hand("shadow")


def identity_pose(hand, joints=None, batch=1):
    q = torch.zeros(batch, hand.dof, dtype=F64) if joints is None else joints
    return hand.pose(torch.eye(3, dtype=F64).expand(len(q), 3, 3), torch.zeros(len(q), 3, dtype=F64), q)


def test_object_sphere_in_palm_box_matches_analytic_depth(shadow):
    """A small sphere pushed delta into the front face of the palm box: depth = box-interior distance."""
    palm = next(p for p in shadow.primitives if p.source == "robot0:C_palm0")
    pose = identity_pose(shadow)
    T = pose.primitive_poses()[0, shadow.primitives.index(palm)]
    assert torch.allclose(T[:3, :3], torch.eye(3, dtype=F64), atol=1e-6)  # palm box axis-aligned at q = 0
    half, centre = torch.as_tensor(palm.size, dtype=F64), T[:3, 3]
    r, delta = 0.008, 0.003
    front = centre[1] - half[1]  # the palm faces -y
    c = torch.stack([centre[0] - 0.011, front - r + delta, centre[2]])
    points = sphere_grid(c, r)
    depth = object_in_hand_depth(pose, points)[0]
    local = points - centre
    inside = (local.abs() < half).all(-1)
    reference = torch.where(inside, (half - local.abs()).amin(-1), torch.zeros_like(depth))
    assert torch.allclose(depth, reference, atol=1e-6)
    assert torch.equal(depth, object_in_hand_depth(pose, points, max_distance=None)[0])  # culled == dense
    assert depth.max().item() == pytest.approx(delta, abs=1e-6)  # the grid's pole is the deepest point
    assert object_in_hand_energy(pose, points).item() == pytest.approx(float(reference.sum()), abs=1e-5)
    far = object_in_hand_depth(pose, points + torch.tensor([0.0, -0.01, 0.0], dtype=F64))  # moved clear
    assert float(far.max()) == 0.0


@pytest.mark.parametrize("mesh_object", [False, True])
def test_hand_points_in_sphere_match_analytic_depth(shadow, mesh_object):
    c, r = torch.tensor([0.0, -0.01, 0.33], dtype=F64), 0.03
    sphere = AnalyticSphere(c, r)
    obj = ObjectModel("test/sphere", trimesh.creation.icosphere(subdivisions=5, radius=r)) if mesh_object else sphere
    pose = identity_pose(shadow)
    hand = pose.surface_points()
    query = hand - c if mesh_object else hand  # the mesh sphere sits at its own origin
    depth = hand_in_object_depth(obj, query)
    reference = torch.relu(r - (hand - c).norm(dim=-1))
    assert float(reference.max()) > 0.01  # the palm is deep inside
    tol = 1e-4 if mesh_object else 1e-12  # icosphere(5) is within ~0.03 mm of the sphere
    assert torch.allclose(depth, reference, atol=tol)
    assert hand_in_object_energy(obj, query).item() == pytest.approx(float(reference.sum()), abs=tol * hand.shape[1])
    assert penetration_depth_sdf(obj, query).item() == pytest.approx(float(reference.max()), abs=tol)


def test_point_cloud_depth_matches_sdf_depth_on_watertight_mesh(shadow):
    """DGA/UniDexGrasp depth (nearest cloud point + normal sign) == max relu(-SDF) up to cloud spacing."""
    obj = ObjectModel("test/sphere", trimesh.creation.icosphere(subdivisions=5, radius=0.03))
    cloud, normals = obj.sample_surface(40000, generator=torch.Generator().manual_seed(0), dtype=F64)
    g = torch.Generator().manual_seed(1)
    B = 6
    q = shadow.joint_limits.double()[:, 0] + torch.rand(B, shadow.dof, generator=g, dtype=F64) * 0.5
    t = torch.tensor([0.0, 0.01, -0.33], dtype=F64) + 0.01 * torch.randn(B, 3, generator=g, dtype=F64)
    t[:, 1] += torch.linspace(-0.02, 0.03, B, dtype=F64)  # from deep to barely touching
    hand = shadow.pose(torch.eye(3, dtype=F64).expand(B, 3, 3), t, q).surface_points()
    cloud_depth = penetration_depth(hand, cloud, normals)
    sdf_depth = penetration_depth_sdf(obj, hand)
    assert float(sdf_depth.max()) > 0.01 and float(sdf_depth.min()) < 0.01
    # 40k points on this sphere are ~0.5 mm apart: the cloud's nearest point is at most that far off
    assert torch.allclose(cloud_depth, sdf_depth, atol=7e-4)
    # with the exact closest points as the "cloud" (one per hand point) the two are identical
    closest, outward = obj.closest_points(hand)
    exact = torch.stack([penetration_depth(hand[b:b + 1], closest[b], outward[b]) for b in range(B)])[:, 0]
    assert torch.allclose(exact, sdf_depth, atol=1e-9)


def test_normal_signed_distance_against_loop():
    g = torch.Generator().manual_seed(3)
    hand = torch.randn(2, 17, 3, generator=g, dtype=F64)
    cloud = torch.randn(2, 40, 3, generator=g, dtype=F64)
    normals = torch.nn.functional.normalize(torch.randn(2, 40, 3, generator=g, dtype=F64), dim=-1)
    s = normal_signed_distance(hand, cloud, normals)
    for b in range(2):
        for i in range(17):
            d = [(cloud[b, j] - hand[b, i]).norm().item() for j in range(40)]
            j = int(np.argmin(d))
            inside = float((cloud[b, j] - hand[b, i]) @ normals[b, j]) > 0
            assert s[b, i].item() == pytest.approx(-d[j] if inside else d[j], abs=1e-12)
    assert torch.equal(penetration_depth(hand, cloud, normals), torch.relu(-s).amax(-1))
    shared = nearest_object_points(hand, cloud[0], normals[0])[0]  # an (N, 3) cloud shared by the batch
    assert torch.allclose(shared[0], nearest_object_points(hand[:1], cloud[:1])[0][0])


def test_gradients_match_finite_differences(shadow):
    obj = ObjectModel("test/sphere", trimesh.creation.icosphere(subdivisions=3, radius=0.03))
    g = torch.Generator().manual_seed(5)
    inner = 0.02 * torch.nn.functional.normalize(torch.randn(1, 6, 3, generator=g, dtype=F64), dim=-1)
    assert torch.autograd.gradcheck(lambda h: hand_in_object_energy(obj, h), (inner.requires_grad_(),))
    cloud = torch.randn(30, 3, generator=g, dtype=F64)
    normals = torch.nn.functional.normalize(cloud.clone(), dim=-1)
    h = (0.8 * torch.randn(1, 8, 3, generator=g, dtype=F64)).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: normal_signed_distance(x, cloud, normals), (h,))
    # object points inside the hand, through FK: d E_pen / d translation
    c, r = torch.tensor([0.0, -0.0041, 0.33], dtype=F64), 0.008
    points = sphere_grid(c, r, 31, 60)
    R, q = torch.eye(3, dtype=F64)[None], torch.zeros(1, shadow.dof, dtype=F64)
    t = torch.zeros(1, 3, dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: object_in_hand_energy(shadow.pose(R, t, q), points), (t,),
                                    eps=1e-7, atol=1e-6)


def test_bad_inputs_raise(shadow):
    pose = identity_pose(shadow)
    with pytest.raises(InvalidInputError, match="points_object"):
        object_in_hand_depth(pose, torch.zeros(2, 5, 3, dtype=F64))  # batch 2 != 1
    with pytest.raises(InvalidInputError, match="hand_points"):
        penetration_depth(torch.zeros(5, 3), torch.zeros(5, 3), torch.zeros(5, 3))
    with pytest.raises(InvalidInputError, match="same shape"):
        normal_signed_distance(torch.zeros(1, 5, 3), torch.zeros(4, 3), torch.zeros(5, 3))

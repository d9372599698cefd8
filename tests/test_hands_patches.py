"""PointPatches: culling a shared cloud a patch at a time gives the dense hand SDF exactly."""

from __future__ import annotations

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand
from equigrasp.hands.patches import PointPatches
from equigrasp.objects import load_object
from equigrasp.physics import object_in_hand_depth

F64 = torch.float64


@pytest.fixture(scope="module")
def scene():
    """Shadow poses wrapped around a cylinder (many object points near or inside the hand)."""
    hand, obj = get_hand("shadow"), load_object("primitives/cylinder_r030_h120")
    g = torch.Generator().manual_seed(3)
    points, _ = obj.sample_surface(600, generator=g, dtype=F64)
    B = 6
    axis = torch.nn.functional.normalize(torch.randn(B, 3, generator=g, dtype=F64), dim=-1)
    from equigrasp.geometry.so3 import exp

    R = exp(axis * 2.0)
    palm = torch.tensor([0.0, -1.0, 0.0], dtype=F64)  # Shadow's palm normal, root frame
    t = -(R @ palm) * 0.07 - (R @ torch.tensor([0.0, 0.0, 0.33], dtype=F64))  # palm near the object
    lo, hi = hand.joint_limits.to(F64).unbind(-1)
    q = lo + (hi - lo) * torch.rand(B, hand.dof, generator=g, dtype=F64)
    return hand, points, R, t, q


def test_patches_partition_the_cloud():
    points = torch.randn(203, 3, dtype=F64, generator=torch.Generator().manual_seed(0))
    patches = PointPatches.build(points, patch_size=16)
    members = patches.member[patches.valid]
    assert sorted(members.tolist()) == list(range(203))
    assert patches.member.shape[1] <= 16
    gap = (patches.patch_points - patches.center[:, None]).norm(dim=-1)
    assert bool((gap[patches.valid] <= patches.radius[:, None].expand_as(gap)[patches.valid] + 1e-12).all())
    assert torch.equal(patches.patch_points, points[patches.member])


@pytest.mark.parametrize("max_distance", [0.0, 0.004, 0.03])
def test_patch_culling_matches_dense_values(scene, max_distance):
    hand, points, R, t, q = scene
    pose = hand.pose(R, t, q)
    P = points[None].expand(len(R), -1, -1)
    with torch.no_grad():
        dense = pose.signed_distance(P, None).clamp_max(max_distance)
        patched = pose.signed_distance(P, max_distance, patches=PointPatches.build(points))
    assert (dense < max_distance).sum() > 20  # the test sees close and penetrating points
    torch.testing.assert_close(patched, dense, atol=1e-12, rtol=0)


def test_patch_culling_gradients_match(scene):
    hand, points, R, t, q = scene
    patches = PointPatches.build(points)
    grads = []
    for use in (None, patches):
        tt, qq = t.clone().requires_grad_(True), q.clone().requires_grad_(True)
        source = points if use is None else use
        depth = object_in_hand_depth(hand.pose(R, tt, qq), source)
        grads.append(torch.autograd.grad(depth.sum(), (tt, qq)))
    assert grads[0][0].abs().max() > 0
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)


def test_patch_errors(scene):
    hand, points, R, t, q = scene
    pose = hand.pose(R, t, q)
    patches = PointPatches.build(points)
    with pytest.raises(InvalidInputError, match="max_distance"):
        pose.signed_distance(points[None].expand(len(R), -1, -1), None, patches=patches)
    with pytest.raises(InvalidInputError, match="patches' own"):
        pose.signed_distance(points[None, :10].expand(len(R), -1, -1), 0.0, patches=patches)
    with pytest.raises(InvalidInputError, match="patches' own"):  # same count, other points
        pose.signed_distance((points + 1e-3)[None].expand(len(R), -1, -1), 0.0, patches=patches)
    with pytest.raises(InvalidInputError, match="non-empty"):
        PointPatches.build(torch.zeros(0, 3))
    with pytest.raises(InvalidInputError, match="NaN"):
        PointPatches.build(torch.full((4, 3), float("nan")))


@pytest.mark.parametrize("shift", [0.0, 50.0])
def test_patch_culling_is_exact_in_float32_away_from_the_origin(scene, shift):
    """Hands and cloud moved 50 m away, in float32: the culled values still equal the dense ones."""
    hand, points, R, t, q = scene
    offset = torch.tensor([shift, -shift, 0.3 * shift], dtype=F64)
    points32 = (points + offset).float()
    pose = hand.pose(R.float(), (t + offset).float(), q.float())
    P = points32[None].expand(len(R), -1, -1)
    with torch.no_grad():
        dense = pose.signed_distance(P, None).clamp_max(0.004)
        patched = pose.signed_distance(P, 0.004, patches=PointPatches.build(points32))
    assert (dense < 0.004).sum() > 20
    torch.testing.assert_close(patched, dense, atol=1e-6 + 1e-6 * shift, rtol=0)  # float32 rounding at |x|

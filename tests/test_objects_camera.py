"""Virtual depth camera: OpenCV axes, points on the visible surface only, coverage, noise, speed."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
import trimesh

from equigrasp.errors import InvalidInputError
from equigrasp.objects import DepthCamera, ObjectModel, backproject, load_object, render_depth

EYE = np.array([0.24, 0.10, 0.15])


def test_look_at_pose_is_opencv():
    camera = DepthCamera.look_at(EYE)
    rotation = camera.T_world_camera[:3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rotation[:, 2], -EYE / np.linalg.norm(EYE), atol=1e-12)  # +z forward
    assert rotation[:, 1] @ np.array([0.0, 0.0, 1.0]) < 0  # +y (image down) points away from world up
    np.testing.assert_allclose(camera.position, EYE)


def test_image_axes_follow_opencv():
    """Identity pose: +z forward, +x to the right (larger u), +y down (larger v)."""
    box = ObjectModel.from_trimesh(trimesh.creation.box((0.02, 0.02, 0.02)), "cube")
    camera = DepthCamera(fx=100.0, fy=100.0, cx=79.5, cy=59.5, width=160, height=120)
    for offset, check in [((0.05, 0, 0), lambda u, v: u.min() > 79.5), ((0, 0.05, 0), lambda u, v: v.min() > 59.5)]:
        T_world_object = np.eye(4)
        T_world_object[:3, 3] = np.add(offset, (0.0, 0.0, 0.3))
        depth = render_depth(box, camera, T_world_object=T_world_object)
        v, u = np.nonzero(depth.numpy())
        assert len(u) > 0 and check(u, v)
    behind = np.eye(4)
    behind[2, 3] = -0.3
    assert render_depth(box, camera, T_world_object=behind).count_nonzero() == 0


def test_frontal_box_depth_is_exact():
    box = ObjectModel.from_trimesh(trimesh.creation.box((0.1, 0.06, 0.04)), "box")
    camera = DepthCamera.look_at((0.0, 0.0, 0.3), up=(0.0, 1.0, 0.0))
    depth = render_depth(box, camera)
    centre = depth[camera.height // 2, camera.width // 2]
    assert centre.item() == pytest.approx(0.28, abs=1e-6)
    hits = depth[depth > 0]
    torch.testing.assert_close(hits, torch.full_like(hits, 0.28), atol=1e-6, rtol=0)


def test_backprojected_points_are_on_the_visible_surface():
    obj = load_object("primitives/torus_r040_t010")
    camera = DepthCamera.look_at(EYE)
    points = backproject(render_depth(obj, camera), camera)
    assert len(points) > 500
    distance = obj.signed_distance(points.double())
    assert distance.abs().max() < 1e-3  # float32 depth; typically ~1e-7 m
    _, normal = obj.closest_points(points.double())
    towards_camera = torch.from_numpy(camera.position) - points.double()
    facing = (normal * towards_camera).sum(-1) / towards_camera.norm(dim=-1)
    assert facing.min() > -1e-3  # no back-facing point


def test_sphere_cloud_covers_exactly_the_visible_cap():
    radius = 0.03
    sphere = load_object("primitives/sphere_r030")
    camera = DepthCamera.look_at(EYE, width=320, height=240)
    depth = render_depth(sphere, camera)
    points = backproject(depth, camera).double()
    centre = torch.from_numpy(EYE)
    # visible iff (c - p) . p > 0, i.e. p . c > r^2 for a sphere at the origin
    assert (points @ centre).min() > radius**2 * (1 - 0.02)
    # the silhouette of a sphere on the optical axis is a circle of radius f tan(asin(r / D))
    distance = np.linalg.norm(EYE)
    expected = np.pi * (camera.fx * np.tan(np.arcsin(radius / distance))) ** 2
    assert depth.count_nonzero().item() == pytest.approx(expected, rel=0.03)


def test_object_pose_moves_the_cloud():
    obj = load_object("primitives/capsule_r020_h120")
    camera = DepthCamera.look_at((0.3, 0.3, 0.4), target=(0.1, 0.0, 0.05))
    T_world_object = np.eye(4)
    T_world_object[:3, 3] = (0.1, 0.0, 0.05)
    points = backproject(render_depth(obj, camera, T_world_object=T_world_object), camera)
    in_object = points.double() - torch.tensor([0.1, 0.0, 0.05], dtype=torch.float64)
    assert len(points) > 100 and obj.signed_distance(in_object).abs().max() < 1e-3


def test_noise_is_reproducible_and_has_the_requested_spread():
    obj = load_object("primitives/box_x150_y040_z040")
    camera = DepthCamera.look_at((0.0, -0.3, 0.0), up=(0.0, 0.0, 1.0))
    clean = render_depth(obj, camera)
    a = render_depth(obj, camera, noise_std=0.002, generator=torch.Generator().manual_seed(5))
    b = render_depth(obj, camera, noise_std=0.002, generator=torch.Generator().manual_seed(5))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    hit = clean > 0
    assert torch.equal(a > 0, hit)
    assert (a - clean)[hit].std().item() == pytest.approx(0.002, rel=0.1)


def test_noise_needs_a_generator():
    obj = load_object("primitives/box_x150_y040_z040")
    camera = DepthCamera.look_at((0.0, -0.3, 0.0), up=(0.0, 0.0, 1.0))
    with pytest.raises(InvalidInputError, match="generator"):
        render_depth(obj, camera, noise_std=0.002)
    assert render_depth(obj, camera, noise_std=0.0).count_nonzero() > 0  # noise-free: nothing drawn


def test_render_is_fast_enough():
    obj = load_object("primitives/torus_r040_t010")  # 9,216 faces
    obj.sdf
    camera = DepthCamera.look_at(EYE)
    start = time.perf_counter()
    render_depth(obj, camera)
    assert time.perf_counter() - start < 1.0


def test_bad_camera_inputs():
    with pytest.raises(InvalidInputError, match="focal"):
        DepthCamera(fx=0.0, fy=1.0, cx=0.0, cy=0.0, width=4, height=4)
    with pytest.raises(InvalidInputError, match="rigid transform"):
        DepthCamera(fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=4, height=4, T_world_camera=2 * np.eye(4))
    with pytest.raises(InvalidInputError, match="coincide"):
        DepthCamera.look_at((0.0, 0.0, 0.0))
    camera = DepthCamera.look_at(EYE)
    with pytest.raises(InvalidInputError, match="shape"):
        backproject(torch.zeros(10, 10), camera)

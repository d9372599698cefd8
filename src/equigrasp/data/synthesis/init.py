"""Initial hand poses around an object, as DexGraspNet initialises them.

For each grasp: a point ``p`` on the object's convex hull (area-uniform) with outward hull
normal ``n``; the palm axis (:attr:`HandModel.palm_normal`) is tilted off ``-n`` by an angle drawn
uniformly in ``[0, cone_angle]`` about a uniform azimuth, the hand is spun uniformly about its
palm axis, and the palm centre is placed at ``p + d n`` with ``d`` uniform in
``[distance_lower, distance_upper]``, i.e. outside the hull, facing the surface. Joints: the
hand's open pose plus Gaussian noise of ``joint_jitter`` times each joint's range, clipped into
the limits. Every draw comes from the caller's ``torch.Generator``.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from equigrasp.data.synthesis.config import SynthesisConfig
from equigrasp.geometry.so3 import exp, require_generator
from equigrasp.hands.model import HandModel
from equigrasp.objects.model import ObjectModel


def palm_frame(hand: HandModel) -> tuple[torch.Tensor, torch.Tensor]:
    """Palm centre (3,) and unit palm normal (3,) in the root frame (open pose), float64.

    The centre is the mean of the palm link's contact candidates in the canonical open pose.
    """
    q = hand.canonical_open_pose().double()[None]
    eye = torch.eye(3, dtype=torch.float64)[None]
    points, _ = hand.pose(eye, torch.zeros(1, 3, dtype=torch.float64), q).contact_candidates()
    on_palm = hand.contact_link_index == hand.link_index(hand.spec.palm_link)
    centre = points[0, on_palm].mean(0) if bool(on_palm.any()) else points[0].mean(0)
    return centre, hand.palm_normal.double()


def hull_surface_samples(obj: ObjectModel, n: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """(n, 3) area-uniform points on the object's convex hull and (n, 3) outward unit face normals (float64)."""
    require_generator(generator, "hull_surface_samples")
    hull = obj.mesh.convex_hull
    areas = torch.as_tensor(np.array(hull.area_faces), dtype=torch.float64)
    face = torch.multinomial(areas, n, replacement=True, generator=generator)
    r = torch.rand(n, 2, generator=generator, dtype=torch.float64)
    s = r[:, :1].sqrt()
    w = torch.cat([1 - s, s * (1 - r[:, 1:]), s * r[:, 1:]], dim=1)
    corners = torch.as_tensor(np.array(hull.vertices), dtype=torch.float64)[torch.as_tensor(np.array(hull.faces))[face]]
    normals = torch.as_tensor(np.array(hull.face_normals), dtype=torch.float64)[face]
    return (w[:, :, None] * corners).sum(1), normals


def rotation_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) rotations taking unit vectors a (3,) or (B, 3) onto b (B, 3), exact (antiparallel: pi turn)."""
    a = a.expand_as(b)
    axis = torch.linalg.cross(a, b, dim=-1)
    sin = axis.norm(dim=-1, keepdim=True)
    cos = (a * b).sum(-1, keepdim=True)
    # antiparallel: any axis perpendicular to a
    helper = torch.where((a[..., :1].abs() < 0.9), torch.tensor([1.0, 0, 0], dtype=a.dtype),
                         torch.tensor([0, 1.0, 0], dtype=a.dtype))
    perp = torch.linalg.cross(a, helper, dim=-1)
    perp = perp / perp.norm(dim=-1, keepdim=True)
    unit_axis = torch.where(sin > 1e-9, axis / sin.clamp_min(1e-12), perp)
    return exp(unit_axis * torch.atan2(sin, cos))


def initial_poses(hand: HandModel, obj: ObjectModel, config: SynthesisConfig, generator: torch.Generator,
                  batch_size: int | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Initial grasps (see the module): rotation (B, 3, 3), translation (B, 3), joints (B, K), float64.

    ``rotation, translation`` are T_object_root; ``B = batch_size or config.batch_size``.
    """
    require_generator(generator, "initial_poses")
    b = config.batch_size if batch_size is None else batch_size
    p, n = hull_surface_samples(obj, b, generator)
    centre, palm = palm_frame(hand)
    # palm axis: -n tilted by theta in [0, cone] about a uniform azimuth
    tilt = config.cone_angle * torch.rand(b, generator=generator, dtype=torch.float64)
    azimuth = 2 * math.pi * torch.rand(b, generator=generator, dtype=torch.float64)
    spin = 2 * math.pi * torch.rand(b, generator=generator, dtype=torch.float64)
    inward = -n
    R_align = rotation_between(torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), inward)
    local = torch.stack([tilt.sin() * azimuth.cos(), tilt.sin() * azimuth.sin(), tilt.cos()], -1)
    axis_object = (R_align @ local[..., None])[..., 0]  # (B, 3) where the palm normal should point
    R_spin = exp(palm[None] * spin[:, None])  # spin about the palm normal, root frame
    rotation = rotation_between(palm, axis_object) @ R_spin
    distance = config.distance_lower + (config.distance_upper - config.distance_lower) * torch.rand(
        b, generator=generator, dtype=torch.float64)
    palm_object = p + distance[:, None] * n
    translation = palm_object - (rotation @ centre)
    limits = hand.joint_limits.double()
    span = limits[:, 1] - limits[:, 0]
    noise = torch.randn(b, hand.dof, generator=generator, dtype=torch.float64)
    joints = hand.canonical_open_pose().double() + config.joint_jitter * span * noise
    joints = torch.minimum(torch.maximum(joints, limits[:, 0]), limits[:, 1])
    return rotation, translation, joints


def facing_pose(hand: HandModel, obj, standoff: float = 0.03) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Root pose (1, 3, 3), (1, 3) and open joints (1, K) that put the open hand on the object's +x
    side, approach direction toward the object, its nearest surface point ``standoff`` (m) from
    the object's bounding box and the centre of its contact pads level with the object's centre.
    ``obj`` needs only ``bounds`` ((2, 3) low and high corners). A fixed, reproducible scene for
    tests and pictures, not a grasp."""
    q = hand.canonical_open_pose()[None]
    R = rotation_between(hand.approach_direction.double(), torch.tensor([[-1.0, 0, 0]], dtype=torch.float64)).float()
    zero = torch.zeros(1, 3)
    points = hand.surface_points(R, zero, q)[0]
    pads = hand.contact_candidates(R, zero, q)[0][0].mean(dim=0)  # centre of the pads and palm
    lo, hi = obj.bounds
    centre = (lo + hi) / 2
    t = torch.tensor([hi[0] + standoff - float(points[:, 0].min()),
                      centre[1] - float(pads[1]), centre[2] - float(pads[2])], dtype=torch.float32)[None]
    return R, t, q

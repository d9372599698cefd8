"""Hand-object penetration, both ways, and the DexGraspAnything / UniDexGrasp depth metric.

Sign convention everywhere: signed distances are NEGATIVE INSIDE (the hand's primitives, the
object mesh); a depth is ``relu(-signed distance)`` >= 0, in metres. Frames: every point is in
the object frame.

* :func:`object_in_hand_depth` / :func:`object_in_hand_energy`: object surface points inside the
  hand's collision primitives (DexGraspNet's ``E_pen``, which sums the positive-inside hand SDF
  over object surface points: the same quantity with the sign flipped).
* :func:`hand_in_object_depth` / :func:`hand_in_object_energy`: hand surface points inside the
  object (exact mesh SDF).
* :func:`normal_signed_distance` and :func:`penetration_depth`: the point-cloud definition used
  by UniDexGrasp, DexGraspAnything and GeoDexGrasp: a hand point ``h`` is inside when its
  nearest object point ``o`` (normal ``n_o``, outward) has ``(o - h) . n_o > 0``; its depth is
  ``|o - h|``; a grasp's penetration depth is the maximum over its hand points.
* :func:`penetration_depth_sdf`: the same metric from the exact object SDF,
  ``max_i relu(-sdf(h_i))``. For a watertight mesh and a dense object cloud the two agree up to
  the cloud's sample spacing (the cloud's nearest point is never nearer than the true surface).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch
from scipy.spatial import cKDTree

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import safe_norm
from equigrasp.hands.patches import PointPatches
from equigrasp.hands.pose import HandPose
from equigrasp.physics._checks import batched_points, cloud_for_batch, same_shape


class SignedDistanceObject(Protocol):
    """Anything with an object-frame SDF, negative inside (e.g. :class:`equigrasp.objects.ObjectModel`)."""

    def signed_distance(self, points: torch.Tensor) -> torch.Tensor: ...


def object_signed_distance(obj: SignedDistanceObject, points: torch.Tensor) -> torch.Tensor:
    """``obj.signed_distance`` of points (..., 3), queried as one flat (M, 3) array and reshaped."""
    return obj.signed_distance(points.reshape(-1, 3)).reshape(points.shape[:-1])


def object_in_hand_depth(pose: HandPose, points_object: torch.Tensor | PointPatches, *,
                         max_distance: float | None = 0.0) -> torch.Tensor:
    """Depth of object points inside the hand's collision primitives.

    Args:
        pose: a posed hand batch (B grasps), e.g. ``hand.pose(R, t, q)``.
        points_object: (N, 3) shared or (B, N, 3) object surface points, object frame; or the
            :class:`~equigrasp.hands.patches.PointPatches` of a shared cloud (same values,
            faster: build it once per object).
        max_distance: forwarded to :meth:`HandPose.signed_distance` (distances above it are
            clamped, which lets it skip far primitive/point pairs); only negative distances
            matter here, so the default 0 loses nothing. None: dense evaluation.

    Returns:
        (B, N) ``relu(-d_hand(o))`` in metres; differentiable in the pose and the points.
    """
    batch = pose.links.shape[0]
    if isinstance(points_object, PointPatches):
        pts = cloud_for_batch(points_object.points.to(pose.links.dtype), batch, "points_object")
        return torch.relu(-pose.signed_distance(pts, max_distance=max_distance, patches=points_object))
    pts = cloud_for_batch(points_object, batch, "points_object")
    return torch.relu(-pose.signed_distance(pts, max_distance=max_distance))


def object_in_hand_energy(pose: HandPose, points_object: torch.Tensor | PointPatches) -> torch.Tensor:
    """DexGraspNet ``E_pen``: sum over object points of their depth inside the hand.

    ``E_pen = sum_j relu(-d_hand(o_j))`` (DexGraspNet sums the positive-inside hand SDF at
    2000 FPS object points). ``points_object`` (N, 3), (B, N, 3) or PointPatches, object frame
    -> (B,) metres.
    """
    return object_in_hand_depth(pose, points_object).sum(dim=-1)


def hand_in_object_depth(obj: SignedDistanceObject, hand_points: torch.Tensor) -> torch.Tensor:
    """Depth of hand points inside the object: ``relu(-sdf_object(h))``.

    Args:
        obj: has ``signed_distance(points (..., 3)) -> (...)``, negative inside (ObjectModel: exact
            mesh SDF with exact gradient).
        hand_points: (B, P, 3) hand surface points, object frame.

    Returns:
        (B, P) metres, differentiable in ``hand_points``.
    """
    return torch.relu(-object_signed_distance(obj, batched_points(hand_points, "hand_points")))


def hand_in_object_energy(obj: SignedDistanceObject, hand_points: torch.Tensor) -> torch.Tensor:
    """Sum over hand points of :func:`hand_in_object_depth`: (B,) metres."""
    return hand_in_object_depth(obj, hand_points).sum(dim=-1)


def penetration_depth_sdf(obj: SignedDistanceObject, hand_points: torch.Tensor) -> torch.Tensor:
    """Per-grasp penetration depth from the exact object SDF: ``max_i relu(-sdf(h_i))``, (B,) metres."""
    return hand_in_object_depth(obj, hand_points).amax(dim=-1)


def nearest_object_points(hand_points: torch.Tensor, object_points: torch.Tensor,
                          object_normals: torch.Tensor | None = None):
    """Nearest object-cloud point of every hand point (exact: a k-d tree, then exact distances).

    Args:
        hand_points: (B, P, 3); object_points: (N, 3) or (B, N, 3); object_normals: like
            ``object_points`` or None. All in the object frame.

    Returns:
        distance (B, P) (differentiable in both clouds), nearest point (B, P, 3), its normal
        (B, P, 3) (None if no normals were given).
    """
    h = batched_points(hand_points, "hand_points")
    o = cloud_for_batch(object_points, h.shape[0], "object_points")
    idx = _nearest_index(h, object_points)
    gather = idx[..., None].expand(-1, -1, 3)
    nearest = torch.gather(o, 1, gather)
    dist = safe_norm(h - nearest)
    if object_normals is None:
        return dist, nearest, None
    same_shape(object_normals, object_points, "object_normals", "object_points")
    normals = torch.gather(cloud_for_batch(object_normals, h.shape[0], "object_normals"), 1, gather)
    return dist, nearest, normals


def _nearest_index(hand: torch.Tensor, cloud: torch.Tensor) -> torch.Tensor:
    """(B, P) index of the nearest point of ``cloud`` ((N, 3) shared or (B, N, 3)); no gradient."""
    query = hand.detach().to("cpu", torch.float64).numpy()
    pts = cloud.detach().to("cpu", torch.float64).numpy()
    if not (np.isfinite(query).all() and np.isfinite(pts).all()):
        raise InvalidInputError("hand and object points must be finite (found NaN or inf); check the poses")
    if pts.ndim == 2 or pts.shape[0] == 1:
        _, idx = cKDTree(pts.reshape(-1, 3)).query(query.reshape(-1, 3))
        idx = idx.reshape(query.shape[:2])
    else:
        idx = np.stack([cKDTree(pts[b]).query(query[b])[1] for b in range(len(query))])
    return torch.as_tensor(idx, dtype=torch.long, device=hand.device)


def normal_signed_distance(hand_points: torch.Tensor, object_points: torch.Tensor,
                           object_normals: torch.Tensor) -> torch.Tensor:
    """Signed distance of hand points to an object cloud with outward normals, negative inside.

    GeoDexGrasp appendix eq. 16 / DexGraspAnything / UniDexGrasp: with ``o`` the nearest object
    point of ``h`` and ``n_o`` its outward normal, ``h`` is inside iff ``(o - h) . n_o > 0``;
    ``s = -|o - h|`` inside and ``+|o - h|`` outside. (Eq. 16 as printed, ``sign((o - h) . n) d``,
    is positive inside; we return the negative-inside sign of this project, so that eq. 17's
    ``max(0, -s)`` penalises penetration, as the cited DexGraspAnything code does.)

    Args:
        hand_points: (B, P, 3); object_points, object_normals: (N, 3) or (B, N, 3); object frame.

    Returns:
        (B, P) metres; differentiable in the points (the sign is piecewise constant).
    """
    dist, nearest, normals = nearest_object_points(hand_points, object_points, object_normals)
    inside = ((nearest - hand_points) * normals).sum(-1) > 0
    return torch.where(inside, -dist, dist)


def penetration_depth(hand_points: torch.Tensor, object_points: torch.Tensor,
                      object_normals: torch.Tensor) -> torch.Tensor:
    """DexGraspAnything / UniDexGrasp penetration depth of each grasp: (B,) metres.

    ``max_i relu(-s_i)`` with ``s`` from :func:`normal_signed_distance` over the grasp's hand
    surface points (B, P, 3) against the object cloud (N, 3) or (B, N, 3) with outward unit
    normals. Report the batch mean in mm; UniDexGrasp calls a grasp valid below 5 mm.
    """
    return torch.relu(-normal_signed_distance(hand_points, object_points, object_normals)).amax(dim=-1)

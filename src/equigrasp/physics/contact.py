"""Contact terms: distance of contact candidates to the object, GeoDexGrasp's two geometric losses.

GeoDexGrasp (appendix B.1) trains its diffusion model with a contact-encouragement loss
``L_c`` (eq. 15) and a normal-signed penetration loss ``L_p`` (eqs. 16-17), both taken from
DexGraspAnything (its ref. [42]: ``SPF_loss`` and ``ERF_loss``). Where the printed equations
and the cited implementation differ we follow the implementation and say so:

* eq. 15 writes ``d_i = min_j |p_i - p_j|`` and sums ``sqrt(d_i)``; the implementation's
  ``d_i`` is the SQUARED nearest distance (a kNN output), so ``sqrt(d_i)`` is the Euclidean
  distance in metres and the threshold test is ``|p_i - p_j| < d_threshold``. We use the
  Euclidean distance (``sqrt(d_i**2)``), i.e. ``L_c = sum_{i in S} |p_i - o_i| / (|S| + eta)``.
* eq. 16's printed sign is positive inside, which with eq. 17 would penalise points OUTSIDE;
  the implementation penalises inside points. See :func:`~equigrasp.physics.penetration.normal_signed_distance`.
* eq. 17's sum runs over the batch (``1/B sum_{i=1}^{B}``): each grasp contributes the maximum
  penetration over its hand points, as in the implementation (a per-grasp max, then the mean).
"""

from __future__ import annotations

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import safe_norm
from equigrasp.physics._checks import batched_points, positive
from equigrasp.physics.penetration import (
    SignedDistanceObject,
    nearest_object_points,
    object_signed_distance,
    penetration_depth,
)

GEODEXGRASP_CONTACT_THRESHOLD = 0.02  # m, DexGraspAnything SPF_loss default thres_dis
GEODEXGRASP_ETA = 1e-5  # DexGraspAnything SPF_loss denominator constant


def contact_distance(obj: SignedDistanceObject, contact_points: torch.Tensor) -> torch.Tensor:
    """Signed distance (B, C) of contact candidates (B, C, 3) to the object surface, negative inside.

    Exact (the object's mesh SDF); differentiable in ``contact_points``; object frame, metres.
    """
    return object_signed_distance(obj, batched_points(contact_points, "contact_points"))


def contact_distance_energy(obj: SignedDistanceObject | None, contact_points: torch.Tensor, *,
                            closest: torch.Tensor | None = None) -> torch.Tensor:
    """DexGraspNet ``E_dis = sum_i |sdf_object(x_i)|`` over contact points (B, C, 3): (B,) metres.

    ``closest`` (B, C, 3): the exact closest surface points of the contacts, if already known
    (e.g. from ``obj.closest_points``, queried for the normals anyway). Then ``E_dis = sum_i
    |x_i - c_i|`` with ``c_i`` held fixed: the same value, and the same gradient, since the
    gradient of the distance to a surface is the unit vector from the closest point (``obj`` may
    then be None).
    """
    if closest is None:
        return contact_distance(obj, contact_points).abs().sum(dim=-1)
    points = batched_points(contact_points, "contact_points")
    if closest.shape != points.shape:
        raise InvalidInputError(f"closest {tuple(closest.shape)} must match contact_points {tuple(points.shape)}")
    return safe_norm(points - closest.detach().to(points.dtype), dim=-1).sum(dim=-1)


def contact_encouragement_loss(hand_points: torch.Tensor, object_points: torch.Tensor, *,
                               threshold: float = GEODEXGRASP_CONTACT_THRESHOLD,
                               eta: float = GEODEXGRASP_ETA, pool_batch: bool = False) -> torch.Tensor:
    """GeoDexGrasp contact-encouragement loss ``L_c`` (appendix eq. 15).

    ``d_i = min_j |p_i - o_j|`` over the object cloud, ``S = {i : d_i < threshold}``,
    ``L_c = sum_{i in S} d_i / (|S| + eta)`` (Euclidean ``d_i``: see the module notes).

    Args:
        hand_points: (B, P, 3) points on the hand's inner surface (phalanges, palm), object frame.
        object_points: (N, 3) or (B, N, 3) object cloud.
        threshold: ``d_threshold`` in metres (DexGraspAnything's default 0.02).
        eta: stability constant (DexGraspAnything: 1e-5).
        pool_batch: False -> (B,) one value per grasp (its own ``S``); True -> a scalar with
            ``S`` pooled over the whole batch, as DexGraspAnything's ``SPF_loss`` computes it.

    Returns:
        (B,) or () metres; differentiable in both clouds (``|S|`` is piecewise constant).
    """
    threshold, eta = positive(threshold, "threshold"), positive(eta, "eta")
    d, _, _ = nearest_object_points(hand_points, object_points)
    near = d < threshold
    close = torch.where(near, d, torch.zeros_like(d))
    if pool_batch:
        return close.sum() / (near.sum() + eta)
    return close.sum(dim=-1) / (near.sum(dim=-1) + eta)


def normal_signed_penetration_loss(hand_points: torch.Tensor, object_points: torch.Tensor,
                                   object_normals: torch.Tensor, *, reduce: bool = True) -> torch.Tensor:
    """GeoDexGrasp penetration penalty ``L_p`` (appendix eqs. 16-17).

    ``L_p = 1/B sum_b max_i max(0, -s_bi)`` with ``s`` the normal-signed distance (negative inside,
    :func:`~equigrasp.physics.penetration.normal_signed_distance`): the batch mean of the
    DexGraspAnything penetration depth.

    Args:
        hand_points: (B, P, 3); object_points, object_normals (outward, unit): (N, 3) or (B, N, 3).
        reduce: True -> scalar mean over the batch; False -> the (B,) per-grasp terms.
    """
    per_grasp = penetration_depth(hand_points, object_points, object_normals)
    if per_grasp.numel() == 0:
        raise InvalidInputError("normal_signed_penetration_loss needs at least one grasp (B >= 1)")
    return per_grasp.mean() if reduce else per_grasp

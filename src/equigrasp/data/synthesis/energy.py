"""The synthesis energy: a weighted sum of named DexGraspNet terms from :mod:`equigrasp.physics`.

=========  =====================================================================================
name       term (per grasp, (B,))
=========  =====================================================================================
fc         ``E_fc`` :func:`~equigrasp.physics.force_closure_energy` of the 4 chosen contacts with the
           object's outward unit normals at their closest surface points, torque about the
           object's centroid (DexGraspNet: the origin of its centred meshes)
dis        ``E_dis`` :func:`~equigrasp.physics.contact_distance_energy`: sum of |object SDF| at them
           (from the closest points already found for the normals: same value and gradient)
pen        ``E_pen`` :func:`~equigrasp.physics.object_in_hand_energy` at the FPS object points
spen       ``E_spen`` :func:`~equigrasp.physics.self_penetration_energy` (primitive form) or
           :func:`~equigrasp.physics.keypoint_self_penetration` (DexGraspNet's keypoint hinge)
joints     ``E_joints`` :func:`~equigrasp.physics.joint_limit_energy`
=========  =====================================================================================

``E = sum_name weight_name * term_name`` (:func:`total_energy`, weights from the config). Frames:
everything in the object frame; the hand pose is T_object_root.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from equigrasp.data.synthesis.config import SynthesisConfig
from equigrasp.errors import InvalidInputError, require
from equigrasp.geometry.pointcloud import farthest_point_sampling
from equigrasp.hands.model import HandModel
from equigrasp.hands.patches import PointPatches
from equigrasp.hands.pose import HandPose
from equigrasp.objects.model import ObjectModel
from equigrasp.physics import (
    SelfCollisionPoints,
    contact_distance_energy,
    force_closure_energy,
    joint_limit_energy,
    keypoint_self_penetration,
    object_in_hand_energy,
    self_penetration_energy,
)

TERM_NAMES = ("fc", "dis", "pen", "spen", "joints")
_DENSE_FACTOR = 4  # dense samples per FPS object point


@dataclass(frozen=True)
class SynthesisProblem:
    """What the energy of one object needs, built once per object (:meth:`build`).

    Attributes:
        hand, obj, config.
        object_points: (N, 3) FPS surface points of the object, object frame (``E_pen``).
        object_patches: the same points as :class:`~equigrasp.hands.patches.PointPatches`
            (what ``E_pen`` queries: same values as the points, faster).
        centre: (3,) torque reference for ``E_fc`` (the mesh centroid), object frame.
        self_samples: primitive samples for ``E_spen`` (``self_penetration="primitive"``), else None.
        keypoint_links: (L',) links whose origins are keypoints (``"keypoint"``), else None.
    """

    hand: HandModel
    obj: ObjectModel
    config: SynthesisConfig
    object_points: torch.Tensor
    object_patches: PointPatches
    centre: torch.Tensor
    self_samples: SelfCollisionPoints | None
    keypoint_links: torch.Tensor | None

    @classmethod
    def build(cls, hand: HandModel, obj: ObjectModel, config: SynthesisConfig, generator: torch.Generator,
              dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu") -> SynthesisProblem:
        """Sample ``config.num_object_points`` FPS object points (draws from ``generator``, on the
        CPU); the tensors the energy reads live on ``device`` (the optimiser works there)."""
        dense, _ = obj.sample_surface(_DENSE_FACTOR * config.num_object_points, generator=generator,
                                      dtype=torch.float64)
        points = dense[farthest_point_sampling(dense, config.num_object_points)].to(dtype=dtype, device=device)
        centre = torch.as_tensor(obj.centroid, dtype=dtype, device=device)
        samples, links = None, None
        if config.self_penetration == "primitive":
            samples = SelfCollisionPoints.for_hand(hand)
            require(torch.device(device).type == "cpu", "self_penetration='primitive' runs on the CPU only; "
                    "use the keypoint form (the presets' fast, quick and flywheel) on another device")
        else:
            links = torch.unique(hand.contact_link_index).to(device)
        return cls(hand, obj, config, points, PointPatches.build(points), centre, samples, links)

    @property
    def device(self) -> torch.device:
        """Where the optimiser's tensors live."""
        return self.object_points.device


def chosen_contacts(pose: HandPose, contact_index: torch.Tensor) -> torch.Tensor:
    """(B, M, 3) the contact candidates picked by ``contact_index`` (B, M), object frame."""
    candidates, _ = pose.contact_candidates()
    if contact_index.dim() != 2 or contact_index.shape[0] != candidates.shape[0]:
        raise InvalidInputError(f"contact_index must be (B={candidates.shape[0]}, M) indices into the hand's "
                                f"{candidates.shape[1]} contact candidates, got {tuple(contact_index.shape)}")
    return torch.gather(candidates, 1, contact_index[..., None].expand(-1, -1, 3))


def self_penetration_term(problem: SynthesisProblem, pose: HandPose) -> torch.Tensor:
    """``E_spen`` (B,) in the form chosen by ``config.self_penetration``."""
    if problem.self_samples is not None:
        return self_penetration_energy(pose, problem.self_samples)
    keypoints = torch.cat([pose.links[:, problem.keypoint_links, :3, 3], pose.fingertip_frames()[..., :3, 3]], 1)
    return keypoint_self_penetration(keypoints, problem.config.spen_threshold)


def energy_terms(problem: SynthesisProblem, pose: HandPose, joints: torch.Tensor, contact_index: torch.Tensor,
                 timings: dict[str, float] | None = None) -> dict[str, torch.Tensor]:
    """Every named term (B,) of posed grasps (see the module table); differentiable in the pose.

    Args:
        pose: ``hand.pose(R, t, q)`` of B grasps; joints: (B, K) the same ``q``.
        contact_index: (B, M) long, indices into the hand's contact candidates.
        timings: if given, the forward seconds of each term are added under its name.
    """
    clock = _Clock(timings)
    with clock("contacts"):
        contacts = chosen_contacts(pose, contact_index)
        closest, normals = problem.obj.closest_points(contacts.detach())
    with clock("fc"):
        fc = force_closure_energy(contacts, normals.to(contacts.dtype), problem.centre.to(contacts.dtype))
    with clock("dis"):
        dis = contact_distance_energy(problem.obj, contacts, closest=closest)
    with clock("pen"):
        pen = object_in_hand_energy(pose, problem.object_patches)
    with clock("spen"):
        spen = self_penetration_term(problem, pose)
    with clock("joints"):
        limits = problem.hand.joint_limits.to(joints)
        jl = joint_limit_energy(joints, limits)
    return {"fc": fc, "dis": dis, "pen": pen, "spen": spen, "joints": jl}


def total_energy(terms: dict[str, torch.Tensor], weights: dict[str, float]) -> torch.Tensor:
    """``sum_name weights[name] * terms[name]`` over :data:`TERM_NAMES`: (B,)."""
    missing = [n for n in TERM_NAMES if n not in terms or n not in weights]
    if missing:
        raise InvalidInputError(f"terms and weights need every term of {TERM_NAMES}; missing {missing}")
    return sum(weights[n] * terms[n] for n in TERM_NAMES)


class _Clock:
    """Context-manager factory adding wall seconds per name into a dict (no-op without one)."""

    def __init__(self, timings: dict[str, float] | None):
        self.timings = timings

    def __call__(self, name: str):
        return _Span(self.timings, name)


class _Span:
    def __init__(self, timings, name):
        self.timings, self.name = timings, name

    def __enter__(self):
        self.start = time.perf_counter()

    def __exit__(self, *exc):
        if self.timings is not None:
            self.timings[self.name] = self.timings.get(self.name, 0.0) + time.perf_counter() - self.start

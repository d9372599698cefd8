"""Analytic force figures: Q1 of the hand's contacts, and the checks of predicted contact forces.

- **Q1** (Ferrari-Canny epsilon, :func:`equigrasp.physics.q1_epsilon`) of each grasp's contacts
  as the hand makes them: one contact per finger / palm group
  (:func:`equigrasp.metrics.contact.group_contacts`), friction ``mu`` cones with 8 edges, torques
  about the object's volume centroid divided by the object's largest distance from it (one
  scale per object, so Q1 compares grasps of an object). Fewer than two contacts: Q1 = 0.
- Where a grasp carries predicted ``contacts``, ``normals`` and ``forces`` (a method such as
  EquiDexFlow predicts them), as EquiDexFlow reports them (method notes §13.2):

  * **friction-violation rate**: the fraction of contact forces outside the Coulomb cone,
    ``|f_t| > mu f_n + 1e-6`` or ``f_n < -1e-6`` with the normal pointing into the object
    (a Grasp's ``normals`` are the object's outward surface normals, so their negation);
  * **wrench residual**: ``|sum_i (f_i, (x_i - c) x f_i) + w_gravity|`` per grasp, torque
    unscaled (N and N m mixed, as EquiDexFlow's figure), ``c`` the object's centroid and
    gravity ``m g`` along the object's -z, with ``m`` the object's volume times ``density``
    (or ``mass`` when given).
"""

from __future__ import annotations

import numpy as np
import torch

from equigrasp.metrics.contact import CONTACT_THRESHOLD_M, group_contacts
from equigrasp.grasp import Grasp
from equigrasp.physics.friction import violates_friction_cone
from equigrasp.physics.q1 import q1_epsilon
from equigrasp.physics.wrench import gravity_wrench, wrench_residual

Q1_EDGES = 8


def hand_q1(hand, obj, grasp: Grasp, *, friction: float,
            threshold: float = CONTACT_THRESHOLD_M) -> np.ndarray:
    """(B,) Q1 of the hand's own contacts (module docstring)."""
    points, normals, valid = group_contacts(hand, obj, grasp, threshold=threshold)
    centre = np.asarray(obj.centroid, dtype=np.float64)
    scale = float(np.linalg.norm(np.asarray(obj.mesh.vertices) - centre, axis=1).max())
    q1 = np.zeros(len(grasp))
    for b in range(len(grasp)):
        keep = valid[b]
        if int(keep.sum()) >= 2:
            q1[b] = q1_epsilon(points[b, keep][None], normals[b, keep][None], friction,
                               num_edges=Q1_EDGES, center=centre, torque_length=scale)[0]
    return q1


def predicted_force_checks(grasp: Grasp, obj, *, friction: float, density: float,
                           mass: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(B,) fraction of each grasp's forces outside the cone and (B,) wrench residual."""
    forces = grasp.forces.double()
    inward = -grasp.normals.double()
    violation = violates_friction_cone(forces, inward, friction).double().mean(dim=1)
    mass = obj.volume * density if mass is None else mass
    gravity = gravity_wrench(mass, dtype=torch.float64)
    centre = torch.as_tensor(obj.centroid, dtype=torch.float64)
    residual = wrench_residual(grasp.contacts.double(), forces, gravity, center=centre)
    return violation.numpy(), residual.numpy()


def force_metrics(grasp: Grasp, obj, hand, *, friction: float, density: float,
                  mass: float | None = None, threshold: float = CONTACT_THRESHOLD_M,
                  per_grasp: dict | None = None) -> dict[str, float]:
    """``q1_mean`` always; ``friction_violation_rate`` and ``wrench_residual`` (means over
    grasps) when the grasps carry contacts, normals and forces. Per-grasp values are added to
    ``per_grasp`` when given."""
    if len(grasp) == 0:
        return {}
    q1 = hand_q1(hand, obj, grasp, friction=friction, threshold=threshold)
    metrics = {"q1_mean": float(q1.mean())}
    per = {"q1": q1.tolist()}
    if all(getattr(grasp, name) is not None for name in ("contacts", "normals", "forces")):
        violation, residual = predicted_force_checks(grasp, obj, friction=friction,
                                                     density=density, mass=mass)
        metrics["friction_violation_rate"] = float(violation.mean())
        metrics["wrench_residual"] = float(residual.mean())
        per.update(friction_violation=violation.tolist(), wrench_residual=residual.tolist())
    if per_grasp is not None:
        per_grasp.update(per)
    return metrics

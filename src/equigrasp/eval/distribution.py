"""How well a generated set of grasps matches a reference set: coverage and earth mover's distance.

Pose distance between two grasps of the same hand on the same object (dimensionless)::

    d(g1, g2) = |t1 - t2| / translation_scale
              + angle(R1^T R2) / rotation_scale
              + sqrt(mean_k (q1_k - q2_k)^2) / joint_scale

with ``t`` the root translation (m), ``angle`` the geodesic rotation angle (rad) and the joint
term the RMS joint difference (rad), so it does not grow with the number of joints. The
defaults (2 cm, 20 deg, 0.2 rad) make each term 1 at a difference one would call "another
grasp"; they are fields of :class:`PoseDistance`, so reports state the values used.

- **coverage**: the fraction of reference grasps whose nearest generated grasp lies within
  ``threshold`` (default 1.0) in ``d``; 0 when nothing was generated.
- **EMD**: the optimal-transport cost between the uniform distributions on the two sets under
  ``d``, computed exactly. For equal sizes it is the optimal one-to-one assignment
  (``scipy.optimize.linear_sum_assignment``; by Birkhoff-von Neumann a permutation is optimal);
  for unequal sizes the transport linear program is solved exactly (HiGHS), each generated grasp
  carrying mass 1/n and each reference grasp 1/m. The means of the three terms under the
  optimal plan are returned too, in their own units (m, deg, rad).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from equigrasp.errors import require
from equigrasp.geometry.so3 import geodesic_distance
from equigrasp.grasp import Grasp


@dataclasses.dataclass(frozen=True)
class PoseDistance:
    """Scales of the three terms of the pose distance, and the coverage threshold."""

    translation_scale: float = 0.02  # m
    rotation_scale: float = math.radians(20.0)  # rad
    joint_scale: float = 0.2  # rad, RMS over joints
    coverage_threshold: float = 1.0  # in units of d

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            require(isinstance(value, (int, float)) and value > 0 and math.isfinite(value),
                    f"PoseDistance.{field.name} must be a positive number, got {value!r}")


def pairwise_terms(a: Grasp, b: Grasp) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Translation distance (n, m) in m, rotation angle (n, m) in rad, RMS joint difference
    (n, m) in rad between every grasp of ``a`` (n) and of ``b`` (m); float64."""
    require(a.hand == b.hand and a.joint_names == b.joint_names,
            f"cannot compare grasps of hands {a.hand!r} and {b.hand!r} (or different joint orders)")
    t = torch.cdist(a.translation.double(), b.translation.double())
    rot = geodesic_distance(a.rotation.double()[:, None], b.rotation.double()[None])
    k = max(len(a.joint_names), 1)
    q = torch.cdist(a.joints.double(), b.joints.double()) / math.sqrt(k)
    return t, rot, q


def pose_distance_matrix(a: Grasp, b: Grasp, config: PoseDistance = PoseDistance()) -> torch.Tensor:
    """(n, m) pose distance ``d`` (module docstring) between grasps of ``a`` and of ``b``."""
    t, rot, q = pairwise_terms(a, b)
    return t / config.translation_scale + rot / config.rotation_scale + q / config.joint_scale


def coverage(generated: Grasp, reference: Grasp, config: PoseDistance = PoseDistance()) -> float:
    """Fraction of ``reference`` grasps with a generated grasp within ``config.coverage_threshold``."""
    require(len(reference) >= 1, "coverage needs at least one reference grasp")
    if len(generated) == 0:
        return 0.0
    nearest = pose_distance_matrix(generated, reference, config).min(dim=0).values  # (m,)
    return float((nearest <= config.coverage_threshold).double().mean())


def transport_plan(cost: np.ndarray) -> np.ndarray:
    """Optimal plan (n, m) between uniform masses 1/n (rows) and 1/m (columns) for ``cost``."""
    from scipy import sparse
    from scipy.optimize import linear_sum_assignment, linprog

    n, m = cost.shape
    plan = np.zeros((n, m))
    if n == m:
        rows, cols = linear_sum_assignment(cost)
        plan[rows, cols] = 1.0 / n
        return plan
    # rows sum to 1/n, columns to 1/m; variables x_ij >= 0, row-major
    rows = sparse.kron(sparse.eye(n), np.ones((1, m)))
    cols = sparse.kron(np.ones((1, n)), sparse.eye(m))
    a_eq = sparse.vstack([rows, cols]).tocsr()[:-1]  # one constraint is implied by the others
    b_eq = np.concatenate([np.full(n, 1.0 / n), np.full(m, 1.0 / m)])[:-1]
    result = linprog(cost.ravel(), A_eq=a_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    require(result.status == 0, f"transport problem failed: {result.message}")
    return np.clip(result.x.reshape(n, m), 0.0, None)


def earth_movers_distance(generated: Grasp, reference: Grasp,
                          config: PoseDistance = PoseDistance()) -> dict[str, float]:
    """Exact EMD between the two sets under ``d``, and the plan's mean terms.

    Returns:
        ``emd`` (units of d), ``translation_m``, ``rotation_deg``, ``joint_rms_rad``: the
        transport-weighted means of the three terms under the optimal plan.
    """
    require(len(generated) >= 1 and len(reference) >= 1,
            "EMD needs at least one generated and one reference grasp")
    t, rot, q = pairwise_terms(generated, reference)
    cost = t / config.translation_scale + rot / config.rotation_scale + q / config.joint_scale
    plan = torch.from_numpy(transport_plan(cost.numpy()))

    def mean(term: torch.Tensor) -> float:
        return float((plan * term).sum())

    return {"emd": mean(cost), "translation_m": mean(t), "rotation_deg": math.degrees(mean(rot)),
            "joint_rms_rad": mean(q)}

"""Physics terms of a grasp: penetration, contact, self-collision, limits, force closure, friction, wrench, Q1.

Torch, batched over B grasps, differentiable unless noted; every point, normal and force is in
the object frame (m, N). Signed distances are negative inside. Contact normals for forces are
INWARD (the direction a finger pushes the object); an object's own normals are outward.

=================================  =========================================================
term                               source
=================================  =========================================================
object_in_hand_energy              DexGraspNet ``E_pen`` (object points inside the hand)
hand_in_object_energy              hand points inside the object (exact object SDF)
penetration_depth                  DexGraspAnything / UniDexGrasp metric (nearest point, normal sign)
contact_distance_energy            DexGraspNet ``E_dis``
contact_encouragement_loss         GeoDexGrasp appendix eq. 15
normal_signed_penetration_loss     GeoDexGrasp appendix eqs. 16-17
self_penetration_energy            exact primitive SDFs at primitive surface samples
keypoint_self_penetration          DexGraspNet ``E_spen``
joint_limit_energy                 DexGraspNet ``E_joints``
force_closure_energy               DexGraspNet ``E_fc = |G vec(N)|^2``
project_friction_cone              exact Coulomb-cone projection; ``soft_cone_map``: EquiDexFlow
wrench_residual                    EquiDexFlow wrench residual
q1_epsilon                         Ferrari-Canny Q1 (numpy, not differentiable)
=================================  =========================================================
"""

from equigrasp.physics.contact import (
    GEODEXGRASP_CONTACT_THRESHOLD,
    GEODEXGRASP_ETA,
    contact_distance,
    contact_distance_energy,
    contact_encouragement_loss,
    normal_signed_penetration_loss,
)
from equigrasp.physics.force_closure import force_closure_energy, grasp_matrix
from equigrasp.physics.friction import (
    decompose_force,
    friction_cone_violation,
    project_friction_cone,
    soft_cone_map,
    violates_friction_cone,
)
from equigrasp.physics.limits import joint_limit_energy, joint_limit_violation
from equigrasp.physics.penetration import (
    SignedDistanceObject,
    hand_in_object_depth,
    hand_in_object_energy,
    nearest_object_points,
    normal_signed_distance,
    object_in_hand_depth,
    object_in_hand_energy,
    penetration_depth,
    penetration_depth_sdf,
)
from equigrasp.physics.q1 import (
    cone_edge_forces,
    grasp_wrench_points,
    hull_margin,
    q1_epsilon,
    tangent_basis,
)
from equigrasp.physics.self_collision import (
    SelfCollisionPoints,
    keypoint_self_penetration,
    self_penetration_depth,
    self_penetration_energy,
    self_penetration_max,
)
from equigrasp.physics.wrench import (
    STANDARD_GRAVITY,
    contact_wrenches,
    gravity_wrench,
    net_wrench,
    wrench_residual,
)

__all__ = [
    "GEODEXGRASP_CONTACT_THRESHOLD",
    "GEODEXGRASP_ETA",
    "STANDARD_GRAVITY",
    "SelfCollisionPoints",
    "SignedDistanceObject",
    "cone_edge_forces",
    "contact_distance",
    "contact_distance_energy",
    "contact_encouragement_loss",
    "contact_wrenches",
    "decompose_force",
    "force_closure_energy",
    "friction_cone_violation",
    "grasp_matrix",
    "grasp_wrench_points",
    "gravity_wrench",
    "hand_in_object_depth",
    "hand_in_object_energy",
    "hull_margin",
    "joint_limit_energy",
    "joint_limit_violation",
    "keypoint_self_penetration",
    "nearest_object_points",
    "net_wrench",
    "normal_signed_distance",
    "normal_signed_penetration_loss",
    "object_in_hand_depth",
    "object_in_hand_energy",
    "penetration_depth",
    "penetration_depth_sdf",
    "project_friction_cone",
    "q1_epsilon",
    "self_penetration_depth",
    "self_penetration_energy",
    "self_penetration_max",
    "soft_cone_map",
    "tangent_basis",
    "violates_friction_cone",
    "wrench_residual",
]

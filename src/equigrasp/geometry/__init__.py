"""Geometry layer: SO(3) / SE(3) / SIM(3) maths, the IPDF rotation grid, IG_SO(3), point clouds, primitive SDFs.

Pure torch (numpy / scipy where natural), no ``torch.nn``. Rotations are ``(..., 3, 3)`` matrices;
quaternions are scalar-first ``(w, x, y, z)``; twists are ordered ``(v, omega)``.
"""

from equigrasp.geometry.igso3 import (
    IGSO3AngleTable,
    igso3_angle_pdf,
    igso3_density,
    igso3_log_density,
    igso3_score,
    sample_igso3,
    sample_igso3_angle,
    sample_igso3_rotvec,
)
from equigrasp.geometry.pointcloud import estimate_normals, farthest_point_sampling, knn
from equigrasp.geometry.primitives import (
    PRIMITIVES,
    points_to_frame,
    primitive_sdf,
    sdf_box,
    sdf_capsule,
    sdf_cylinder,
    sdf_ellipsoid,
    sdf_sphere,
)
from equigrasp.geometry.se3 import (
    se3_adjoint,
    se3_apply,
    se3_compose,
    se3_exp,
    se3_from_matrix,
    se3_inverse,
    se3_log,
    se3_to_matrix,
    so3_left_jacobian,
    so3_left_jacobian_inverse,
    so3_right_jacobian,
    so3_right_jacobian_inverse,
)
from equigrasp.geometry.sim3 import Sim3
from equigrasp.geometry.so3 import (
    exp as so3_exp,
    geodesic_distance,
    hat,
    log as so3_log,
    matrix_to_quaternion,
    matrix_to_rot6d,
    project_to_so3,
    quaternion_to_matrix,
    random_rotation,
    require_generator,
    rot6d_to_matrix,
    slerp,
    vee,
)
from equigrasp.geometry.rotation_grid import (
    SO3_VOLUME,
    cell_volume,
    covering_radius,
    grid_size,
    healpix_pix2ang_nested,
    so3_grid,
)

__all__ = [
    "IGSO3AngleTable", "igso3_angle_pdf", "igso3_density", "igso3_log_density", "igso3_score",
    "sample_igso3", "sample_igso3_angle", "sample_igso3_rotvec",
    "estimate_normals", "farthest_point_sampling", "knn",
    "PRIMITIVES", "points_to_frame", "primitive_sdf", "sdf_box", "sdf_capsule", "sdf_cylinder",
    "sdf_ellipsoid", "sdf_sphere",
    "se3_adjoint", "se3_apply", "se3_compose", "se3_exp", "se3_from_matrix", "se3_inverse", "se3_log",
    "se3_to_matrix", "so3_left_jacobian", "so3_left_jacobian_inverse", "so3_right_jacobian",
    "so3_right_jacobian_inverse",
    "Sim3",
    "so3_exp", "geodesic_distance", "hat", "so3_log", "matrix_to_quaternion", "matrix_to_rot6d",
    "project_to_so3", "quaternion_to_matrix", "random_rotation", "require_generator", "rot6d_to_matrix",
    "slerp", "vee",
    "SO3_VOLUME", "cell_volume", "covering_radius", "grid_size", "healpix_pix2ang_nested", "so3_grid",
]

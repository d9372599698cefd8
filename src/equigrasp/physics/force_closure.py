"""Grasp matrix and DexGraspNet's force-closure energy ``E_fc``.

The grasp matrix maps the stacked contact forces ``vec(F) = (f_1, ..., f_M)`` (3M) to the net
wrench on the object about a centre ``c`` (force first, then torque):

    G = [G_1 ... G_M],  G_i = [ I_3 ; [x_i - c]_x ]  (6 x 3),  w = G vec(F) = (sum f_i, sum (x_i - c) x f_i).

DexGraspNet (``energy.py``) builds ``g`` of shape (B, 3M, 6) with rows ``[I_3, [x_i]_x]`` per
contact (its 3 x 9 ``transformation_matrix`` turns ``x`` into ``[x]_x``) and takes
``E_fc = |n^T g|^2`` with the unit contact normals ``n`` stacked (3M). Its torque rows are
``n_i^T [x_i]_x = (n_i x x_i)^T``, the negative of the physical torque ``x_i x n_i``, so
``g^T`` is ``G`` (``c = 0``) with the torque rows negated and ``E_fc = |G vec(N)|^2`` exactly:
the squared net wrench of unit normal forces, ``|sum n_i|^2 + |sum x_i x n_i|^2``. It is zero
when unit normal pushes balance in force and torque; it does not depend on which way ALL
normals point (inward or outward), but it does on the centre (DexGraspNet: the object frame
origin, its meshes being centred).
"""

from __future__ import annotations

import torch

from equigrasp.geometry.so3 import hat
from equigrasp.physics._checks import batched_points, relative_to_center, same_shape


def grasp_matrix(contacts: torch.Tensor, center: torch.Tensor | None = None) -> torch.Tensor:
    """Grasp matrix ``G`` (B, 6, 3M) with blocks ``[I_3; [x_i - c]_x]`` (see the module).

    Args:
        contacts: (B, M, 3) contact points, object frame (m).
        center: torque reference point (3,) or (B, 3); None: the object frame origin.
    """
    x = relative_to_center(batched_points(contacts, "contacts"), center)
    b, m, _ = x.shape
    eye = torch.eye(3, dtype=x.dtype, device=x.device).expand(b, m, 3, 3)
    blocks = torch.cat([eye, hat(x)], dim=-2)  # (B, M, 6, 3)
    return blocks.permute(0, 2, 1, 3).reshape(b, 6, 3 * m)


def force_closure_energy(contacts: torch.Tensor, normals: torch.Tensor,
                         center: torch.Tensor | None = None) -> torch.Tensor:
    """DexGraspNet ``E_fc = |G vec(N)|^2`` (B,), ``G`` from :func:`grasp_matrix`.

    Args:
        contacts: (B, M, 3) contact points; normals: (B, M, 3) unit contact normals (all inward
            or all outward); object frame.
        center: torque reference (3,) or (B, 3); None: origin (as DexGraspNet).

    Returns:
        (B,) in N^2-like units of a unit force (force part) plus m^2 (torque part); differentiable.
    """
    same_shape(normals, contacts, "normals", "contacts")
    n = batched_points(normals, "normals")
    w = grasp_matrix(contacts, center) @ n.reshape(n.shape[0], -1, 1)
    return (w[..., 0] ** 2).sum(dim=-1)

"""MultiDex / GenDexGrasp ``<robot>.pt`` (and Scene-Diffuser's ``shadowhand.pt``) -> ShadowHand.

The file is ``{'info', 'metadata'}``; each metadata entry is ``(q, object_name)`` with q a
33-vector: translation (3, m), the 6D rotation (first two columns of R, orthogonalised
symmetrically as GenDexGrasp's HandModel does), 24 joints in sr_grasp URDF order. The pose is
that of the URDF root link ``forearm`` in the object frame. Scene-Diffuser entries are
``(q, R_o, object_name)`` with the cloud rotated by R_o: T_object_forearm = [R_o^T R_q | R_o^T t_q].
T_mount_forearm = [I | (0, 0.020, 0.043)]; joints map position-wise with four sign flips
(see ``_common``). Loaded with ``torch.load(weights_only=True)`` only.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from equigrasp.data.importers._common import (
    as_tensor,
    files_in,
    fit_to_limits,
    group,
    mount_from_forearm,
    safe_torch_load,
    urdf_shadow_to_gym,
)
from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp


def symmetric_rot6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(B, 6) [x_raw, y_raw] -> (B, 3, 3) with columns x, y, z; x and y are orthogonalised
    symmetrically about their bisector (GenDexGrasp's ``robust_compute_rotation_matrix_from_ortho6d``)."""
    def unit(v):
        return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)

    x, y = unit(d6[:, 0:3]), unit(d6[:, 3:6])
    middle, orth = unit(x + y), unit(x - y)
    x, y = unit(middle + orth), unit(middle - orth)
    z = unit(torch.cross(x, y, dim=-1))
    return torch.stack([x, y, z], dim=-1)


def _check_rot6d(d6: torch.Tensor, where: str) -> None:
    """A clear error unless the (6,) columns [x_raw, y_raw] span a plane (non-zero, not parallel):
    otherwise they name no rotation and the orthogonalisation returns zeros."""
    x, y = d6[:3], d6[3:]
    sine = torch.linalg.cross(x, y).norm() / (x.norm() * y.norm()).clamp_min(1e-300)
    if not (float(x.norm()) > 1e-9 and float(y.norm()) > 1e-9 and float(sine) > 1e-6):
        raise InvalidInputError(f"{where}: the 6D rotation q[3:9] = {[round(float(v), 6) for v in d6]} has a zero "
                                "or parallel column, so it names no rotation; fix or drop that grasp")


def shadow_from_urdf_forearm(R_object_forearm, t_object_forearm, q_urdf, out_of_range: str,
                             source: str, names: list[str]) -> dict[str, Grasp]:
    """Forearm poses (B,3,3), (B,3) and (B, 24) URDF joints of B grasps on objects ``names``
    -> {object name: Grasp} of gym ShadowHand grasps (root ``robot0:hand mount``)."""
    from equigrasp.hands import get_hand

    hand = get_hand("shadow")
    joint_names = tuple(hand.joint_names)
    R, t = mount_from_forearm(R_object_forearm, t_object_forearm)
    joints, keep = fit_to_limits(urdf_shadow_to_gym(q_urdf), hand.joint_limits, out_of_range,
                                 source, joint_names)
    rows: dict[str, list[int]] = {}
    for i, name in enumerate(names):
        if keep[i]:
            rows.setdefault(name, []).append(i)
    return {name: Grasp("shadow", R[idx].float(), t[idx].float(), joints[idx].float(),
                        joint_names, object_id=name)
            for name, idx in rows.items()}


def _metadata(data: object, source: str) -> list:
    if not isinstance(data, dict) or "metadata" not in data:
        raise InvalidInputError(f"{source}: expected a dict with 'metadata' (MultiDex .pt layout)")
    meta = data["metadata"]
    if not isinstance(meta, (list, tuple)) or not meta:
        raise InvalidInputError(f"{source}: 'metadata' must be a non-empty list of grasp entries")
    return list(meta)


def read_multidex_file(path: Path, out_of_range: str = "clip") -> dict[str, Grasp]:
    """One MultiDex or Scene-Diffuser ``.pt`` -> {object name: Grasp}."""
    source = str(path)
    meta = _metadata(safe_torch_load(path), source)
    Rs, ts, qs, names = [], [], [], []
    for i, entry in enumerate(meta):
        if not isinstance(entry, (list, tuple)) or len(entry) not in (2, 3) or not isinstance(entry[-1], str):
            raise InvalidInputError(f"{source}: metadata[{i}] must be (q33, name) or "
                                    "(q33, R_o, name) (Scene-Diffuser)")
        q = as_tensor(entry[0], (33,), f"metadata[{i}] q", source)
        _check_rot6d(q[3:9], f"{source}: metadata[{i}]")
        R_q = symmetric_rot6d_to_matrix(q[None, 3:9])[0]
        t_q = q[:3]
        if len(entry) == 3:  # Scene-Diffuser: the object cloud was rotated by R_o
            R_o = as_tensor(entry[1], (3, 3), f"metadata[{i}] R_o", source)
            R_q, t_q = R_o.T @ R_q, R_o.T @ t_q
        Rs.append(R_q)
        ts.append(t_q)
        qs.append(q[9:])
        names.append(entry[-1])
    return shadow_from_urdf_forearm(torch.stack(Rs), torch.stack(ts), torch.stack(qs),
                                    out_of_range, source, names)


def import_multidex(path: str | os.PathLike, *, out_of_range: str = "clip") -> dict[str, Grasp]:
    """A MultiDex / Scene-Diffuser ``.pt`` (or folder of them) -> {object name: Grasp}.

    ``out_of_range``: the source's ranges are wider than gym's for WRJ2, WRJ1, the J4
    abductions, THJ4 and THJ3: ``clip`` (default) clamps into gym's limits, ``drop`` discards
    such grasps, ``error`` raises."""
    return group(item for p in files_in(path, (".pt", ".pth"), "multidex")
                 for item in read_multidex_file(p, out_of_range).items())

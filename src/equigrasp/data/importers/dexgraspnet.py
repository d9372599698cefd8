"""DexGraspNet (``data/dataset/<code>.npy``) -> ShadowHand grasps.

Each file is a pickled 1-D object array of dicts with ``qpos`` (28 named floats) and ``scale``.
The source hand (``mjcf/shadow_hand_wrist_free.xml``) is rooted at ``robot0:palm`` with no wrist
joints; its pose is ``WRJRx/y/z`` (transforms3d Euler 'sxyz', R = Rz Ry Rx) and ``WRJTx/y/z``
(m). With T_mount_palm = [I | (0, 0.010, 0.290)] (gym ``robot.xml``, wrist angles zero):
R_object_mount = R, t_object_mount = t - R (0, 0.010, 0.290), WRJ1 = WRJ0 = 0. Finger joint
names, signs and ranges are gym's. The object is the source mesh multiplied by ``scale``; the
grasp is not scaled, so grasps are grouped per (code, scale): key ``<code>-scale<s>``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from equigrasp.data.importers._common import (
    as_tensor,
    files_in,
    fit_to_limits,
    group,
    scaled_name,
)
from equigrasp.data.importers.safe_pickle import load_npy
from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp

PALM_IN_MOUNT = (0.0, 0.010, 0.290)
FINGER_JOINTS = tuple(f"robot0:{f}J{i}" for f, top in
                      (("FF", 3), ("MF", 3), ("RF", 3), ("LF", 4), ("TH", 4))
                      for i in range(top, -1, -1))
POSE_KEYS = ("WRJRx", "WRJRy", "WRJRz", "WRJTx", "WRJTy", "WRJTz")


def euler_sxyz_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """(B, 3) static-axes x, y, z Euler angles -> (B, 3, 3) R = Rz(c) Ry(b) Rx(a)."""
    a, b, c = angles.unbind(-1)
    one, zero = torch.ones_like(a), torch.zeros_like(a)

    def stack(rows):
        return torch.stack([torch.stack(r, -1) for r in rows], -2)

    rx = stack([(one, zero, zero), (zero, a.cos(), -a.sin()), (zero, a.sin(), a.cos())])
    ry = stack([(b.cos(), zero, b.sin()), (zero, one, zero), (-b.sin(), zero, b.cos())])
    rz = stack([(c.cos(), -c.sin(), zero), (c.sin(), c.cos(), zero), (zero, zero, one)])
    return rz @ ry @ rx


def _entry_values(entry: object, index: int, source: str) -> tuple[list[float], float]:
    if not isinstance(entry, dict) or "qpos" not in entry or "scale" not in entry:
        raise InvalidInputError(f"{source}: entry {index} is not a dict with 'qpos' and 'scale'; "
                                "expected DexGraspNet dataset output")
    qpos = entry["qpos"]
    if not isinstance(qpos, dict):
        raise InvalidInputError(f"{source}: entry {index} 'qpos' is not a dict of named joints")
    missing = [k for k in (*POSE_KEYS, *FINGER_JOINTS) if k not in qpos]
    if missing:
        raise InvalidInputError(f"{source}: entry {index} qpos lacks {missing}")
    try:
        values = [float(qpos[k]) for k in (*POSE_KEYS, *FINGER_JOINTS)]
        scale = float(entry["scale"])
    except (TypeError, ValueError):
        raise InvalidInputError(f"{source}: entry {index} has non-numeric qpos or scale") from None
    if not scale > 0:
        raise InvalidInputError(f"{source}: entry {index} scale must be positive, got {scale}")
    return values, scale


def read_dexgraspnet_file(path: Path, out_of_range: str = "clip") -> dict[str, Grasp]:
    """One DexGraspNet ``<code>.npy`` -> {``<code>-scale<s>``: Grasp} (ShadowHand, mount frame)."""
    from equigrasp.hands import get_hand

    source = str(path)
    array = load_npy(path)
    if array.dtype != object or array.ndim != 1 or len(array) == 0:
        raise InvalidInputError(f"{source}: expected a non-empty 1-D object array of dicts, got "
                                f"dtype {array.dtype} shape {array.shape}")
    rows, scales = zip(*(_entry_values(e, i, source) for i, e in enumerate(array)))
    values = as_tensor(np.array(rows), (len(rows), 6 + len(FINGER_JOINTS)), "qpos", source)
    R = euler_sxyz_to_matrix(values[:, 0:3])
    t = values[:, 3:6] - R @ torch.tensor(PALM_IN_MOUNT, dtype=R.dtype)
    hand = get_hand("shadow")
    names = tuple(hand.joint_names)
    joints = torch.zeros(len(rows), len(names), dtype=torch.float64)
    joints[:, [names.index(n) for n in FINGER_JOINTS]] = values[:, 6:]
    joints, keep = fit_to_limits(joints, hand.joint_limits, out_of_range, source, names)
    scale_t = torch.tensor(scales, dtype=torch.float64)
    items = []
    for s in sorted(set(scales)):
        mask = keep & (scale_t == s)
        if mask.any():
            key = scaled_name(path.stem, s)
            items.append((key, Grasp("shadow", R[mask].float(), t[mask].float(),
                                     joints[mask].float(), names, object_id=key)))
    return dict(items)


def import_dexgraspnet(path: str | os.PathLike, *, out_of_range: str = "clip") -> dict[str, Grasp]:
    """A DexGraspNet ``.npy`` or a folder of them -> {object key: Grasp}.

    ``out_of_range``: ``clip`` (default) clamps joints into gym's limits (DexGraspNet's ranges
    are the same, so this only removes round-off), ``drop`` discards such grasps, ``error`` raises."""
    return group(item for p in files_in(path, (".npy",), "dexgraspnet")
                 for item in read_dexgraspnet_file(p, out_of_range).items())

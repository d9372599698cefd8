"""ACRONYM ``<Category>_<id>_<scale>.h5`` -> Panda grasps with success labels.

``grasps/transforms`` (N, 4, 4) is T_object_gripper in metres, the object being the mesh
``object/file`` multiplied by ``object/scale``. The ACRONYM gripper frame has its origin at the
hand base, approach +z and the fingers at x = +-0.041; our ``hand`` body (Menagerie
``franka_emika_panda/hand.xml``) has the fingers sliding along y. So p_acronym = Rz(+90 deg)
p_hand and T_object_hand = T_object_gripper [Rz(+90 deg) | 0]. ``gripper/configuration``
(default [0.04]) is each finger's opening: finger_joint1 = finger_joint2 = it.
``grasps/qualities/flex/object_in_gripper`` becomes ``scores`` (1.0 success, 0.0 failure) so
positives and negatives stay labelled. No pickles: HDF5 via h5py, bytes fields decoded.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import torch

from equigrasp.data.importers._common import as_tensor, files_in, fit_to_limits, group
from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp

SUCCESS_KEY = "grasps/qualities/flex/object_in_gripper"
DEFAULT_OPENING = 0.04


def rz(angle: float) -> torch.Tensor:
    """(3, 3) rotation about +z by ``angle`` rad."""
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


R_GRIPPER_HAND = rz(math.pi / 2)  # p_acronym = Rz(+90 deg) p_hand


def decode(value: object) -> str:
    """An HDF5 string (bytes, numpy bytes, 0-d or 1-element array) as str."""
    value = np.asarray(value)
    value = value.reshape(-1)[0] if value.size == 1 else value
    if isinstance(value, (bytes, np.bytes_)):
        return value.decode("utf-8")
    return str(value)


def _read(path: Path) -> dict[str, object]:
    import h5py

    source = str(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise InvalidInputError(f"{source} is not a readable HDF5 file ({exc}); expected ACRONYM .h5") from None
    with f:
        for key in ("grasps/transforms", SUCCESS_KEY):
            if key not in f or not isinstance(f[key], h5py.Dataset):
                raise InvalidInputError(f"{source}: missing dataset {key!r}; not an ACRONYM grasp file")
        out = {"transforms": f["grasps/transforms"][()], "success": f[SUCCESS_KEY][()]}
        out["configuration"] = f["gripper/configuration"][()] if "gripper/configuration" in f else None
        out["type"] = decode(f["gripper/type"][()]) if "gripper/type" in f else "panda"
        out["file"] = decode(f["object/file"][()]) if "object/file" in f else None
        out["scale"] = float(np.asarray(f["object/scale"][()]).reshape(-1)[0]) if "object/scale" in f else None
    return out


def read_acronym_file(path: Path, out_of_range: str = "clip") -> dict[str, Grasp]:
    """One ACRONYM ``.h5`` -> {file stem: Grasp} (hand ``panda``, scores = success flag)."""
    from equigrasp.hands import get_hand

    source = str(path)
    raw = _read(path)
    if raw["type"] != "panda":
        raise InvalidInputError(f"{source}: gripper/type is {raw['type']!r}; only 'panda' maps onto a registered hand")
    T = np.asarray(raw["transforms"])
    n = T.shape[0] if T.ndim == 3 else -1
    if n <= 0:
        raise InvalidInputError(f"{source}: grasps/transforms has shape {T.shape}, expected (N, 4, 4) with N > 0")
    T = as_tensor(T, (n, 4, 4), "grasps/transforms", source)
    success = as_tensor(np.asarray(raw["success"]).reshape(-1), (n,), SUCCESS_KEY, source)
    if not torch.allclose(T[:, 3], torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=T.dtype), atol=1e-6):
        raise InvalidInputError(f"{source}: grasps/transforms are not homogeneous transforms (last row != 0 0 0 1)")
    opening = DEFAULT_OPENING if raw["configuration"] is None else float(np.asarray(raw["configuration"]).reshape(-1)[0])
    hand = get_hand("panda")
    names = tuple(hand.joint_names)
    joints = torch.full((n, len(names)), opening, dtype=torch.float64)
    joints, keep = fit_to_limits(joints, hand.joint_limits, out_of_range, source, names)
    R = T[:, :3, :3] @ R_GRIPPER_HAND
    grasp = Grasp("panda", R[keep].float(), T[keep, :3, 3].float(), joints[keep].float(), names,
                  scores=(success[keep] > 0.5).float(), object_id=path.stem)
    grasp.validate(source=source)
    return {path.stem: grasp} if len(grasp) else {}


def acronym_object(path: str | os.PathLike) -> tuple[str | None, float | None]:
    """(``object/file``, ``object/scale``) of an ACRONYM file: the mesh the grasps are on."""
    raw = _read(Path(path))
    return raw["file"], raw["scale"]


def import_acronym(path: str | os.PathLike, *, out_of_range: str = "clip") -> dict[str, Grasp]:
    """An ACRONYM ``.h5`` (or folder of them) -> {file stem: Grasp}, scores 1.0 / 0.0."""
    return group(item for p in files_in(path, (".h5", ".hdf5"), "acronym")
                 for item in read_acronym_file(p, out_of_range).items())

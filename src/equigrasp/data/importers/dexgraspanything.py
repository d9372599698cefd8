"""DexGraspAnything ``.pt`` (one per source dataset) -> ShadowHand grasps.

``{'info', 'metadata'}``; each metadata entry is a dict with ``rotations`` (3x3 R),
``translations`` (b), ``joint_positions`` (24, MultiDex URDF order), ``object_name`` and
``scale``. The forearm pose in the object frame is [R | R b] (``visual.py``); the hand URDF and
joint map are MultiDex's. ``scale`` means what its source dataset means (DexGraspNet multiplies
the mesh by it, UniDexGrasp divides), so the grasp is kept as stored and the object key carries
the scale: ``<object_name>-scale<s>``.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from equigrasp.data.importers._common import (
    as_tensor,
    files_in,
    group,
    safe_torch_load,
    scaled_name,
)
from equigrasp.data.importers.multidex import _metadata, shadow_from_urdf_forearm
from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp

ENTRY_KEYS = ("rotations", "translations", "joint_positions", "object_name")


def read_dexgraspanything_file(path: Path, out_of_range: str = "clip") -> dict[str, Grasp]:
    """One DexGraspAnything ``.pt`` -> {``<object_name>[-scale<s>]``: Grasp}."""
    source = str(path)
    Rs, ts, qs, names = [], [], [], []
    for i, entry in enumerate(_metadata(safe_torch_load(path), source)):
        if not isinstance(entry, dict) or any(k not in entry for k in ENTRY_KEYS):
            raise InvalidInputError(f"{source}: metadata[{i}] must be a dict with keys {ENTRY_KEYS}")
        if not isinstance(entry["object_name"], str):
            raise InvalidInputError(f"{source}: metadata[{i}] object_name must be a string")
        R = as_tensor(entry["rotations"], (3, 3), f"metadata[{i}] rotations", source)
        b = as_tensor(entry["translations"], (3,), f"metadata[{i}] translations", source)
        scale = entry.get("scale")
        if scale is not None:
            scale = float(as_tensor(scale, (), f"metadata[{i}] scale", source))
        Rs.append(R)
        ts.append(R @ b)
        qs.append(as_tensor(entry["joint_positions"], (24,), f"metadata[{i}] joint_positions", source))
        names.append(scaled_name(entry["object_name"], scale))
    return shadow_from_urdf_forearm(torch.stack(Rs), torch.stack(ts), torch.stack(qs),
                                    out_of_range, source, names)


def import_dexgraspanything(path: str | os.PathLike, *, out_of_range: str = "clip") -> dict[str, Grasp]:
    """A DexGraspAnything ``.pt`` (or folder of them) -> {object key: Grasp}; ``out_of_range``
    as for :func:`~equigrasp.data.importers.multidex.import_multidex`."""
    return group(item for p in files_in(path, (".pt", ".pth"), "dexgraspanything")
                 for item in read_dexgraspanything_file(p, out_of_range).items())

"""Pieces shared by the importers: joint-limit policy, the sr_grasp URDF -> gym ShadowHand joint
map (MultiDex, DexGraspAnything), a safe ``torch.load`` and grouping grasps per object."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from pathlib import Path

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp

log = logging.getLogger("equigrasp.data.importers")

OUT_OF_RANGE_POLICIES = ("clip", "drop", "error")

# sr_grasp_description/urdf/shadowhand.urdf joint order as MultiDex stores it (REFERENCE.md).
# Position i maps onto position i of the gym order (URDF XXJn -> gym XXJ(n-1), WRJ2 -> WRJ1).
URDF_SHADOW_JOINTS = ("WRJ2", "WRJ1", "FFJ4", "FFJ3", "FFJ2", "FFJ1", "MFJ4", "MFJ3", "MFJ2",
                      "MFJ1", "RFJ4", "RFJ3", "RFJ2", "RFJ1", "LFJ5", "LFJ4", "LFJ3", "LFJ2",
                      "LFJ1", "THJ5", "THJ4", "THJ3", "THJ2", "THJ1")
URDF_FLIPPED = ("FFJ4", "MFJ4", "THJ2", "THJ1")
# T_mount_forearm = [I | FOREARM_IN_MOUNT]: the URDF root link `forearm` in gym's `robot0:hand mount`.
FOREARM_IN_MOUNT = (0.0, 0.020, 0.043)


def urdf_shadow_to_gym(q_urdf: torch.Tensor) -> torch.Tensor:
    """(B, 24) joints in MultiDex URDF order -> (B, 24) gym ShadowHand joints (same positions,
    signs flipped for URDF FFJ4, MFJ4, THJ2, THJ1)."""
    sign = torch.tensor([-1.0 if n in URDF_FLIPPED else 1.0 for n in URDF_SHADOW_JOINTS],
                        dtype=q_urdf.dtype)
    return q_urdf * sign


def mount_from_forearm(R_object_forearm: torch.Tensor, t_object_forearm: torch.Tensor):
    """(B,3,3), (B,3) T_object_forearm (sr_grasp URDF root) -> T_object_mount (gym root)."""
    offset = torch.tensor(FOREARM_IN_MOUNT, dtype=t_object_forearm.dtype)
    return R_object_forearm, t_object_forearm - R_object_forearm @ offset


def fit_to_limits(joints: torch.Tensor, limits: torch.Tensor, policy: str,
                  source: str, joint_names: tuple[str, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """Apply the out-of-range policy to (B, K) joints against (K, 2) limits.

    Returns (joints, keep): ``clip`` clamps into the limits and keeps all; ``drop`` keeps only
    grasps already within them (1e-4 tolerance); ``error`` raises on the first violation."""
    if policy not in OUT_OF_RANGE_POLICIES:
        raise InvalidInputError(f"out_of_range must be one of {OUT_OF_RANGE_POLICIES}, got {policy!r}")
    lo, hi = limits[:, 0].to(joints), limits[:, 1].to(joints)
    outside = (joints < lo - 1e-4) | (joints > hi + 1e-4)
    bad_rows = outside.any(dim=1)
    if bad_rows.any():
        i, j = (int(v) for v in outside.nonzero()[0])
        detail = (f"{int(bad_rows.sum())} of {len(joints)} grasps have joints outside the hand's "
                  f"limits (first: grasp {i} {joint_names[j]} = {float(joints[i, j]):.4f} not in "
                  f"[{float(lo[j]):.4f}, {float(hi[j]):.4f}])")
        if policy == "error":
            raise InvalidInputError(f"{source}: {detail}; pass out_of_range='clip' or 'drop'")
        log.warning("%s: %s; %s", source, detail, "clipped" if policy == "clip" else "dropped")
    keep = torch.ones(len(joints), dtype=torch.bool) if policy == "clip" else ~bad_rows
    return torch.minimum(torch.maximum(joints, lo), hi), keep


def safe_torch_load(path: str | os.PathLike) -> object:
    """``torch.load(path, weights_only=True)``; any failure becomes InvalidInputError."""
    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(f"{path} does not exist; pass a .pt file or a folder of them")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - unpickling errors come in many types
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InvalidInputError(
            f"{path}: refused or unreadable with torch.load(weights_only=True) ({first}); only "
            "tensors, numpy-free builtin containers and strings are admitted, never arbitrary "
            "pickled objects") from None


def as_tensor(value: object, shape: tuple[int, ...], what: str, source: str) -> torch.Tensor:
    """float64 tensor of exactly ``shape`` (or raise InvalidInputError naming ``what``)."""
    try:
        t = torch.as_tensor(value, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError):
        raise InvalidInputError(f"{source}: {what} is not numeric (got {type(value).__name__})") from None
    if tuple(t.shape) != shape:
        raise InvalidInputError(f"{source}: {what} has shape {tuple(t.shape)}, expected {shape}")
    if not torch.isfinite(t).all():
        raise InvalidInputError(f"{source}: {what} contains NaN or infinity")
    return t


def group(items: Iterable[tuple[str, Grasp]]) -> dict[str, Grasp]:
    """Concatenate grasps that share an object name; keys keep first-seen order."""
    buckets: dict[str, list[Grasp]] = {}
    for name, grasp in items:
        buckets.setdefault(name, []).append(grasp)
    return {name: Grasp.cat(gs) for name, gs in buckets.items()}


def scaled_name(name: str, scale: float | None) -> str:
    """Object key: the source name, suffixed by the mesh scale when the source has one."""
    return name if scale is None else f"{name}-scale{scale:.4f}"


def files_in(path: str | os.PathLike, suffixes: tuple[str, ...], fmt: str) -> list[Path]:
    """``path`` itself if a file, else its files with one of ``suffixes`` (sorted)."""
    path = Path(path)
    if path.is_file():
        return [path]
    if path.is_dir():
        found = sorted(p for p in path.iterdir() if p.is_file() and p.suffix in suffixes)
        if found:
            return found
        raise InvalidInputError(f"{path} holds no {'/'.join(suffixes)} files of format {fmt!r}")
    raise InvalidInputError(f"{path} does not exist; pass a {fmt} file or a folder of them")

"""The main job until a learned model ships: load the default hand and object, check them, draw them.

It does not generate grasps: the hand is shown in its canonical open pose, palm toward the
object, a few centimetres away from it.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
import trimesh

from equigrasp._io import atomic_write
from equigrasp.hands import HandModel, get_hand
from equigrasp.objects import ObjectModel, load_object, object_set

DEFAULT_HAND = "shadow"
STANDOFF_M = 0.03


def default_object_id() -> str:
    """The default object: a bottle-sized cylinder (radius 30 mm, height 120 mm)."""
    ids = object_set("primitives")
    preferred = "primitives/cylinder_r030_h120"
    return preferred if preferred in ids else ids[0]


def resolve_object(object_ref: str | None) -> ObjectModel:
    """An object id of a built-in set, or a path to a mesh file (metres)."""
    if object_ref is None:
        return load_object(default_object_id())
    if os.path.exists(object_ref):
        return ObjectModel.from_file(object_ref)
    return load_object(object_ref)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b."""
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1 + 1e-9:  # opposite: turn by pi about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def facing_pose(hand: HandModel, obj: ObjectModel, standoff: float = STANDOFF_M
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Root pose (1,3,3), (1,3) and open joints (1,K) that put the open hand on the object's +x side,
    approach direction toward the object, its nearest surface point ``standoff`` from the object's
    bounding box and the centre of its contact pads level with the object's centre."""
    q = hand.canonical_open_pose()[None]
    approach = hand.approach_direction.double().numpy()
    R = torch.from_numpy(_rotation_between(approach, np.array([-1.0, 0, 0]))).float()[None]
    zero = torch.zeros(1, 3)
    points = hand.surface_points(R, zero, q)[0]
    pads = hand.contact_candidates(R, zero, q)[0][0].mean(dim=0)  # centre of the pads and palm
    lo, hi = obj.bounds
    centre = (lo + hi) / 2
    t = torch.tensor([hi[0] + standoff - float(points[:, 0].min()),
                      centre[1] - float(pads[1]), centre[2] - float(pads[2])],
                     dtype=torch.float32)[None]
    return R, t, q


def posed_link_meshes(hand: HandModel, rotation: torch.Tensor, translation: torch.Tensor,
                      joints: torch.Tensor) -> list[trimesh.Trimesh]:
    """The hand's visual meshes (one per link) posed by FK, object frame; batch of one."""
    T_object_link = hand.forward_kinematics(rotation, translation, joints)[0].double().numpy()
    meshes = []
    for link, mesh in hand.link_meshes().items():
        posed = mesh.copy()
        posed.apply_transform(T_object_link[hand.link_index(link)])
        meshes.append(posed)
    return meshes


def run_demo(hand_name: str = DEFAULT_HAND, object_id: str | None = None,
             out_dir: str | os.PathLike = "demo") -> Iterator[str]:
    """Load, check and draw; yields the lines to print. Writes ``scene.png`` and ``scene.json``."""
    out = Path(out_dir)
    start = time.perf_counter()
    hand = get_hand(hand_name)
    obj = resolve_object(object_id)
    yield (f"hand {hand.name}: {hand.dof} joints, {len(hand.link_names)} links, "
           f"{len(hand.surface_link_index)} surface points, {len(hand.contact_link_index)} "
           f"contact candidates, {len(hand.primitives)} collision primitives")
    extents = " x ".join(f"{1000 * e:.0f}" for e in obj.extents)
    yield f"object {obj.name}: {extents} mm, volume {obj.volume * 1e6:.1f} cm^3"

    R, t, q = facing_pose(hand, obj)
    hand_points = hand.surface_points(R, t, q)[0]
    clearance = float(obj.signed_distance(hand_points).min())
    cloud, _ = obj.sample_surface(2048, generator=torch.Generator().manual_seed(0))
    inside_hand = int((hand.signed_distance(cloud[None].float(), R, t, q) < 0).sum())
    yield (f"open hand placed {1000 * clearance:.1f} mm from the object surface "
           f"({inside_hand} object points inside the hand)")

    picture = out / "scene.png"
    title = (f"{hand.name} (open pose) beside {obj.name} -- no grasp: "
             "equigrasp has no trained model yet")
    from equigrasp.viz import draw_scene

    draw_scene(picture, obj.mesh, posed_link_meshes(hand, R, t, q), title=title)
    summary = {
        "hand": hand.name, "object": obj.name, "joint_names": list(hand.joint_names),
        "rotation": R[0].tolist(), "translation": t[0].tolist(), "joints": q[0].tolist(),
        "clearance_m": clearance, "note": "open hand beside the object; not a grasp",
    }
    with atomic_write(out / "scene.json", "w") as f:
        json.dump(summary, f, indent=2)
    yield f"wrote {picture} and {out / 'scene.json'} in {time.perf_counter() - start:.1f} s"

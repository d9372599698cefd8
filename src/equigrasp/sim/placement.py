"""Putting a grasp into a scene's MjData, and measuring what the judge measures.

Small functions shared by the shake test and the closing helper: place object and hand, read
the object's pose, and measure hand-object penetration from MuJoCo's own contacts.
"""

from __future__ import annotations

import mujoco
import numpy as np

from equigrasp.errors import InvalidInputError
from equigrasp.sim.scene import Scene


def check_grasp_arrays(scene: Scene, pose: np.ndarray, vectors: dict[str, np.ndarray | None], *,
                       pose_name: str = "T_object_root") -> None:
    """Raise InvalidInputError unless ``pose`` is a finite (4, 4) matrix and every non-None
    joint vector in ``vectors`` (name -> array) is finite with shape (K,)."""
    k = len(scene.joint_names)
    if np.shape(pose) != (4, 4) or not np.all(np.isfinite(pose)):
        raise InvalidInputError(f"{pose_name} must be a finite (4, 4) matrix, got shape {np.shape(pose)}")
    for name, q in vectors.items():
        if q is not None and (np.shape(q) != (k,) or not np.all(np.isfinite(q))):
            raise InvalidInputError(
                f"{name} must be finite with shape ({k},) for hand {scene.hand_name!r}, got {np.shape(q)}")


def place(scene: Scene, data: mujoco.MjData, T_world_object: np.ndarray, T_world_root: np.ndarray,
          joints: np.ndarray, grasp_joints: np.ndarray) -> None:
    """Reset ``data`` and put the object at ``T_world_object`` (at rest) and the hand at
    ``T_world_root`` with ``joints`` (positions and actuator targets). The object mocap goes to
    the object's pose (the hold weld stays as the model has it: inactive).

    The palm mocap (hands with arm joints) goes to the palm's pose at ``grasp_joints``, so the
    arm joints are held at the grasp's values whatever ``joints`` says about the fingers.
    Ends with ``mj_forward``.
    """
    mujoco.mj_resetData(scene.model, data)
    a = scene.object_qpos
    data.qpos[a:a + 3] = T_world_object[:3, 3]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T_world_object[:3, :3], dtype=np.float64).ravel())
    data.qpos[a + 3:a + 7] = quat
    data.mocap_pos[scene.object_mocap], data.mocap_quat[scene.object_mocap] = T_world_object[:3, 3], quat
    if scene.palm_mocap >= 0:
        scene.hand.set_state(data, T_world_root, grasp_joints)
        mujoco.mj_kinematics(scene.model, data)
        data.mocap_pos[scene.palm_mocap] = data.xpos[scene.palm_body]
        data.mocap_quat[scene.palm_mocap] = data.xquat[scene.palm_body]
    scene.hand.set_state(data, T_world_root, joints)
    mujoco.mj_forward(scene.model, data)


def object_pose(scene: Scene, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """(3,) tracked point (centre of mass, or frame origin per ``config.tracked_point``) and (3, 3)
    rotation of the object in the world (after a forward pass)."""
    point = data.xipos if scene.config.tracked_point == "com" else data.xpos
    return point[scene.object_body].copy(), data.xmat[scene.object_body].reshape(3, 3).copy()


def pose_change(start: tuple[np.ndarray, np.ndarray], now: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    """Distance (m) between the two centres of mass and geodesic angle (rad) between the rotations.

    The angle uses ``2 asin(|R1 - R0|_F / (2 sqrt 2))``, exact and well conditioned near 0.
    """
    distance = float(np.linalg.norm(now[0] - start[0]))
    chord = np.linalg.norm(now[1] - start[1]) / (2.0 * np.sqrt(2.0))
    return distance, float(2.0 * np.arcsin(min(1.0, chord)))


def self_penetration(scene: Scene, data: mujoco.MjData) -> float:
    """Deepest hand-hand penetration (m, >= 0) among the contacts already in ``data``."""
    hand_geoms = {int(g) for g in scene.hand_geoms}
    depth = 0.0
    for i in range(data.ncon):
        contact = data.contact[i]
        if int(contact.geom1) in hand_geoms and int(contact.geom2) in hand_geoms:
            depth = max(depth, -float(contact.dist))
    return depth


def hand_object_contacts(scene: Scene, data: mujoco.MjData, margin: float) -> tuple[float, tuple[str, ...]]:
    """Penetration depth (m, >= 0) and the hand links within ``margin`` of the object, at the
    configuration already in ``data``.

    Runs collision detection with the object geoms' margin raised to ``margin`` (restored
    afterwards), so every hand-object geom pair closer than ``margin`` yields a contact whose
    ``dist`` is MuJoCo's signed distance (negative: penetration depth of that convex pair).
    The depth is the largest over pairs; it does not add up overlaps of several pairs.
    """
    model = scene.model
    saved = model.geom_margin[scene.object_geoms].copy()
    try:
        model.geom_margin[scene.object_geoms] = margin
        mujoco.mj_collision(model, data)
        depth, links = 0.0, set()
        hand_geoms = {int(g) for g in scene.hand_geoms}
        for i in range(data.ncon):
            contact = data.contact[i]
            g1, g2 = int(contact.geom1), int(contact.geom2)
            on_object = (model.geom_bodyid[g1] == scene.object_body, model.geom_bodyid[g2] == scene.object_body)
            hand_geom = g2 if on_object[0] else g1
            if on_object[0] == on_object[1] or hand_geom not in hand_geoms:
                continue
            depth = max(depth, -float(contact.dist))
            if contact.dist < margin:
                links.add(model.body(int(model.geom_bodyid[hand_geom])).name)
    finally:
        model.geom_margin[scene.object_geoms] = saved
        mujoco.mj_collision(model, data)
    return depth, tuple(sorted(links))

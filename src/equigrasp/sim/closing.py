"""Close a hand's fingers onto an object in simulation until they touch it.

Useful to turn a rough hand placement into a grasp whose joints rest on the surface (the
calibration tests build their wrapped power grasp this way, and data synthesis can snap fingers
to contact). The object is pinned where it is by the scene's ``object_hold`` weld while the
fingers close, so it cannot be pushed away.
"""

from __future__ import annotations

import mujoco
import numpy as np

from equigrasp.sim.placement import check_grasp_arrays, place
from equigrasp.sim.scene import Scene


def close_fingers(scene: Scene, T_object_root: np.ndarray, start_joints: np.ndarray,
                  target_joints: np.ndarray, *, duration: float = 1.0, increments: int = 100,
                  lead: float = 0.05) -> np.ndarray:
    """Close the fingers with a bounded effort, the object pinned; return the joints at rest.

    The joint targets move from ``start_joints`` toward ``target_joints`` in ``increments``
    equal steps, but never lead a joint's actual position by more than ``lead`` (rad, or m for
    slides): a finger blocked by the object presses with at most about ``kp * lead`` and the
    joints distal to a blocked link keep closing, so fingers wrap around the object.

    Args:
        T_object_root: (4, 4) hand root pose in the object frame (held by the mocap welds).
        start_joints: (K,) initial joints (should not penetrate the object).
        target_joints: (K,) where to close toward, e.g. the joint limits in the closing
            direction; arm joints (Shadow's wrist) stay at ``start_joints``.
        duration: simulated seconds for the whole closing.
        increments: number of target increments (each held ``duration / increments`` s).
        lead: the largest target lead over the actual joint position.

    Returns:
        (K,) joint positions at the end.
    """
    start = np.asarray(start_joints, np.float64)
    target = np.asarray(target_joints, np.float64).copy()
    check_grasp_arrays(scene, np.asarray(T_object_root), {"start_joints": start, "target_joints": target})
    target[scene.rule.arm_joints] = start[scene.rule.arm_joints]
    model, data = scene.model, mujoco.MjData(scene.model)
    place(scene, data, np.eye(4), np.asarray(T_object_root, np.float64), start, start)
    data.eq_active[scene.object_hold] = 1
    steps = max(1, round(duration / increments / model.opt.timestep))
    for i in range(1, increments + 1):
        q = data.qpos[scene.hand.joint_qpos]
        command = np.clip(start + (target - start) * i / increments, q - lead, q + lead)
        data.ctrl[scene.hand.actuators] = scene.hand.ctrl_from_joints(command)
        mujoco.mj_step(model, data, nstep=steps)
    return data.qpos[scene.hand.joint_qpos].copy()

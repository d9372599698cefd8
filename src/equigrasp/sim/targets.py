"""The default pregrasp / squeeze rule: open or close a grasp along its closing direction.

The field's baseline (DexGraspBench, for methods that give one pose) uses ``0.9 q`` as pregrasp
and ``1.1 q`` as squeeze, which assumes the open hand is ``q = 0``. For hands whose open pose is
not zero (Panda: fingers open at 0.04 m) that scaling would move joints the wrong way, so the
rule is written relative to the hand's canonical open pose ``q_open``::

    target = q_open + s * (q - q_open)       s = pregrasp_scale (< 1) or squeeze_scale (> 1)

``q - q_open`` is the closing direction of each joint; ``s < 1`` opens the fingers slightly,
``s > 1`` drives the targets past the grasp toward the object. For Shadow, Allegro and LEAP
``q_open = 0`` and this is exactly ``0.9 q`` / ``1.1 q``. Arm joints (between the root and the
palm: Shadow's WRJ1, WRJ0) are not fingers and keep the grasp's value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClosingRule:
    """What the rule needs to know about a hand (joint order of the hand).

    Attributes:
        open_joints: (K,) canonical open pose.
        joint_limits: (K, 2) joint ranges.
        arm_joints: (J,) indices of joints between the root body and the palm link.
    """

    open_joints: np.ndarray
    joint_limits: np.ndarray
    arm_joints: np.ndarray

    def targets(self, joints: np.ndarray, scale: float) -> np.ndarray:
        """(K,) ``q_open + scale * (q - q_open)`` for finger joints, ``q`` for arm joints.

        A pregrasp (``scale <= 1``) is clipped into the joint limits; squeeze targets past a
        limit are left as they are (the actuators' control range clamps them).
        """
        q = np.asarray(joints, dtype=np.float64)
        target = self.open_joints + scale * (q - self.open_joints)
        target[self.arm_joints] = q[self.arm_joints]
        if scale <= 1.0:
            target = np.clip(target, self.joint_limits[:, 0], self.joint_limits[:, 1])
        return target


def closing_rule(hand) -> ClosingRule:
    """The :class:`ClosingRule` of a HandModel."""
    return ClosingRule(open_joints=hand.canonical_open_pose().double().numpy(),
                       joint_limits=hand.joint_limits.double().numpy(),
                       arm_joints=np.array(arm_joints(hand), dtype=np.int64))


def arm_joints(hand) -> list[int]:
    """Indices (hand order) of the joints on the bodies from the palm link up to the root body."""
    model = hand.mj_model
    root, body = model.body(hand.root_body).id, model.body(hand.spec.palm_link).id
    names = []
    while body not in (0, root):
        names += [model.joint(j).name for j in range(model.njnt) if model.jnt_bodyid[j] == body]
        body = int(model.body_parentid[body])
    return sorted(hand.joint_names.index(n) for n in names if n in hand.joint_names)

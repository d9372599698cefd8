"""Reference grasps that calibrate the judge (used by its tests and benchmarks).

:func:`wrapped_cylinder_grasp` builds a ShadowHand power grasp on the primitive cylinder
``primitives/cylinder_r030_h120`` (radius 3 cm, length 12 cm) honestly, in MuJoCo: the open hand
is placed with its palm 2 mm from the cylinder, the cylinder's axis across the palm (tilted 15
degrees in the palm plane, shifted 2 cm toward the little finger), and
:func:`~equigrasp.sim.closing.close_fingers` closes the four fingers (J2, J1, J0 toward 1.571
rad) and the thumb (THJ3 toward 1.222, THJ0 toward -1.2 rad) onto the pinned cylinder until they
rest on it. The joints where they stop are the grasp; the judge then tests it from scratch.

The default placement was picked from a sweep of placements (``bench/judge_settings.py``: gap,
height, offset, tilt, thumb targets) as one whose closed grasp passes both presets with margin.
"""

from __future__ import annotations

import numpy as np

from equigrasp.errors import InvalidInputError
from equigrasp.sim.closing import close_fingers
from equigrasp.sim.scene import Scene

CYLINDER = "primitives/cylinder_r030_h120"
_RADIUS = 0.03
_PALM_FACE_Y = -0.0011  # the palm collision box's front face, root frame (palm normal -y)


def cylinder_placement(gap: float = 0.002, height: float = 0.35, shift: float = -0.02,
                       tilt_deg: float = -15.0) -> np.ndarray:
    """(4, 4) T_object_root of the open hand around the cylinder (before closing).

    Args:
        gap: palm face to cylinder surface (m).
        height: cylinder axis height along the root z axis (fingers point along +z; the palm
            spans about 0.28-0.38 m, the knuckles are at 0.385 m).
        shift: cylinder centre along root x (negative: toward the little finger).
        tilt_deg: cylinder axis turned in the palm plane (about root y) away from root x.
    """
    t = np.radians(tilt_deg)
    tilt = np.array([[np.cos(t), 0.0, np.sin(t)], [0.0, 1.0, 0.0], [-np.sin(t), 0.0, np.cos(t)]])
    # object axes in the root frame: cylinder axis (object z) along root x, object x along root y
    R_root_object = tilt @ np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    T_root_object = np.eye(4)
    T_root_object[:3, :3] = R_root_object
    T_root_object[:3, 3] = [shift, _PALM_FACE_Y - _RADIUS - gap, height]
    return np.linalg.inv(T_root_object)


def power_grasp_targets(joint_names, thumb_rotation: float = 0.0, thumb_twist: float = 0.0) -> np.ndarray:
    """(24,) closing targets: finger J2, J1, J0 at 1.571, THJ3 1.222, THJ0 -1.2, and the given
    THJ4 (``thumb_rotation``) and THJ1 (``thumb_twist``); everything else 0."""
    names = list(joint_names)
    target = np.zeros(len(names))
    for finger in ("FF", "MF", "RF", "LF"):
        for j in (2, 1, 0):
            target[names.index(f"robot0:{finger}J{j}")] = 1.571
    target[names.index("robot0:THJ3")] = 1.222
    target[names.index("robot0:THJ0")] = -1.2
    target[names.index("robot0:THJ4")] = thumb_rotation
    target[names.index("robot0:THJ1")] = thumb_twist
    return target


def wrapped_cylinder_grasp(scene: Scene, T_object_root: np.ndarray | None = None,
                           target: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(T_object_root (4, 4), joints (24,)) of a power grasp closed in ``scene``.

    ``scene`` must hold the shadow hand and the cylinder ``primitives/cylinder_r030_h120``.
    Defaults: :func:`cylinder_placement` and :func:`power_grasp_targets` with their defaults.
    """
    if scene.hand_name != "shadow" or scene.object_name != CYLINDER:
        raise InvalidInputError(f"the wrapped power grasp needs a scene of 'shadow' on {CYLINDER!r}, "
                                f"got {scene.hand_name!r} on {scene.object_name!r}")
    T_object_root = cylinder_placement() if T_object_root is None else T_object_root
    target = power_grasp_targets(scene.joint_names) if target is None else target
    joints = close_fingers(scene, T_object_root, np.zeros(len(scene.joint_names)), target, duration=1.0)
    return T_object_root, joints

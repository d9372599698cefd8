"""Franka Emika Panda hand (2 slide joints, mirrored), from MuJoCo Menagerie.

Root body ``hand``. In the root frame: the fingers point along +z (approach), they slide
along +-y; ``finger_joint1``/``finger_joint2`` are each finger's opening (0 closed, 0.04 m
fully open). The two joints mirror each other: in simulation an equality ties them and one
position actuator drives their mean (one tendon), so grasps should give them equal values.
Finger frames have their pad (inner face) on -y. The palm and finger collision meshes are
fitted with primitives; the fingertip pad boxes are kept as they are.
"""

from __future__ import annotations

import mujoco

from equigrasp._assets import asset_path
from equigrasp.hands.mjcf import load_mjcf_hand
from equigrasp.hands.spec import ActuatorGroup, ContactLink, Fingertip, GraspableExtent, HandSpec

ROOT = "hand"
_MODEL = "envpool_assets_mujoco_large/mujoco/playground/assets/mujoco_menagerie/franka_emika_panda/hand.xml"


def load() -> mujoco.MjSpec:
    """The hand alone, root at the identity (see :func:`equigrasp.hands.mjcf.load_mjcf_hand`)."""
    return load_mjcf_hand(asset_path("envpool-assets-mujoco-large", _MODEL, extra="panda"), ROOT)


SPEC = HandSpec(
    name="panda",
    load=load,
    root_body=ROOT,
    palm_link=ROOT,
    # centre of the pad on each finger's inner face
    fingertips=(Fingertip("left", "left_finger", (0.0, 0.0, 0.045)),
                Fingertip("right", "right_finger", (0.0, 0.0, 0.045))),
    contact_links=(ContactLink("left_finger", (0.0, -1.0, 0.0), 32),
                   ContactLink("right_finger", (0.0, -1.0, 0.0), 32)),
    palm_normal=(0.0, 0.0, 1.0),
    approach_direction=(0.0, 0.0, 1.0),
    open_pose={"finger_joint1": 0.04, "finger_joint2": 0.04},
    actuator_groups=(ActuatorGroup(("finger_joint1", "finger_joint2")),),
    kp=100.0,  # the menagerie actuator: 100 N/m on the fingers' mean opening, damping 10
    kv=10.0,
    force_limit=100.0,
    surface_points=1024,
    # the shortest extent must fit the 80 mm opening; any length the object loader accepts
    graspable_extent=GraspableExtent(min_longest=0.01, max_longest=2.0, max_shortest=0.08),
    extra="panda",
)

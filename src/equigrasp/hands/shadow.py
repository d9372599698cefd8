"""ShadowHand (24 joints), from the gymnasium-robotics model shipped in ``envpool-assets``.

Root body ``robot0:hand mount`` (``reach.xml`` puts it at a fixed world pose; that pose is
dropped). In the root frame, at zero wrist angles: fingers point along +z, the palm faces -y
(fingers flex toward -y), the thumb sits on the +x side. Wrist at (0, 0.010, 0.256), palm at
(0, 0.010, 0.290), both unrotated.

Simulation choice: the real hand couples each finger's J0 and J1 through one tendon
(``T_FFJ1c`` etc. in the model file, one actuator on J1). Grasp data of the field
(DexGraspNet) gives J0 and J1 independently and the field's simulators drive each joint with
its own PD target, so here every one of the 24 joints gets its own position actuator and the
coupling tendons are dropped. Grasps with J0 != J1 are reproduced as written.
"""

from __future__ import annotations

import mujoco

from equigrasp._assets import asset_path
from equigrasp.hands.mjcf import load_mjcf_hand
from equigrasp.hands.spec import ContactLink, Fingertip, GraspableExtent, HandSpec

ROOT = "robot0:hand mount"
_MODEL = "envpool_assets/mujoco/robotics/assets/hand/reach.xml"
_FINGERS = (("index", "ff"), ("middle", "mf"), ("ring", "rf"), ("little", "lf"))


def load() -> mujoco.MjSpec:
    """The hand alone, root at the identity (see :func:`equigrasp.hands.mjcf.load_mjcf_hand`)."""
    return load_mjcf_hand(asset_path("envpool-assets", _MODEL), ROOT)


def _contacts() -> tuple[ContactLink, ...]:
    links = []
    for _, f in _FINGERS:  # finger pads face -y in the phalanx frames (flexion about +x)
        links += [ContactLink(f"robot0:{f}middle", (0.0, -1.0, 0.0), 16),
                  ContactLink(f"robot0:{f}distal", (0.0, -1.0, 0.0), 16)]
    # thumb: THJ1 and THJ0 flex about y toward -x of the phalanx frames
    links += [ContactLink("robot0:thmiddle", (-1.0, 0.0, 0.0), 16),
              ContactLink("robot0:thdistal", (-1.0, 0.0, 0.0), 16),
              ContactLink("robot0:palm", (0.0, -1.0, 0.0), 48)]
    return tuple(links)


SPEC = HandSpec(
    name="shadow",
    load=load,
    root_body=ROOT,
    palm_link="robot0:palm",
    # the model's tip sites S_fftip..S_thtip: on the distal axis, 5 mm (thumb 7.5 mm) short of the end
    fingertips=tuple(Fingertip(n, f"robot0:{f}distal", (0.0, 0.0, 0.026)) for n, f in _FINGERS)
    + (Fingertip("thumb", "robot0:thdistal", (0.0, 0.0, 0.0275)),),
    contact_links=_contacts(),
    palm_normal=(0.0, -1.0, 0.0),
    approach_direction=(0.0, -1.0, 0.0),
    open_pose={},  # all zeros: fingers straight, thumb in the palm plane
    kp=5.0,
    kv=0.1,
    surface_points=2048,
    surface_weights={"robot0:forearm": 0.1},  # 0.28 m^2 of forearm would take most of the budget
    # shadow-v1: 40 mm objects pass 10-17 % of candidates, 93 mm-thick ones 11-17 %, the 110 mm
    # sphere and the 121 mm-thick piggybank none (0 of 1024 each)
    graspable_extent=GraspableExtent(min_longest=0.04, max_longest=0.25, max_shortest=0.12),
    # MuJoCo Menagerie's collision geoms, DexGraspBench's hand (scripts/extract_menagerie_shadow.py)
    benchmark_geometry="shadow_menagerie.json",
)

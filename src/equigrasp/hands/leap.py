"""LEAP hand, right (16 joints), from MuJoCo Menagerie in ``envpool-assets-mujoco-large``.

Root body ``palm``. In the root frame at zero joints: fingers point along +x, the palm faces
-z (fingers flex toward -z), the thumb sticks out along +y. Phalanx frames (if_md, if_ds ...)
have the pad on their -x side and the finger along -y; the thumb's proximal (th_px) pad is +x,
its distal (th_ds) pad -x. The fingertip collision meshes are fitted with primitives.
"""

from __future__ import annotations

import mujoco

from equigrasp._assets import asset_path
from equigrasp.hands.mjcf import load_mjcf_hand
from equigrasp.hands.spec import ContactLink, Fingertip, GraspableExtent, HandSpec

ROOT = "palm"
_MODEL = "envpool_assets_mujoco_large/mujoco/playground/assets/mujoco_menagerie/leap_hand/right_hand.xml"
_FINGERS = (("index", "if"), ("middle", "mf"), ("ring", "rf"))


def load() -> mujoco.MjSpec:
    """The hand alone, root at the identity (see :func:`equigrasp.hands.mjcf.load_mjcf_hand`)."""
    return load_mjcf_hand(asset_path("envpool-assets-mujoco-large", _MODEL, extra="leap"), ROOT)


def _contacts() -> tuple[ContactLink, ...]:
    links = []
    for _, f in _FINGERS:
        links += [ContactLink(f"{f}_md", (-1.0, 0.0, 0.0), 16), ContactLink(f"{f}_ds", (-1.0, 0.0, 0.0), 16)]
    links += [ContactLink("th_px", (1.0, 0.0, 0.0), 16), ContactLink("th_ds", (-1.0, 0.0, 0.0), 16),
              ContactLink("palm", (0.0, 0.0, -1.0), 48)]
    return tuple(links)


SPEC = HandSpec(
    name="leap",
    load=load,
    root_body=ROOT,
    palm_link=ROOT,
    # on the axis of the rubber tip, 5 mm short of the end of the distal link
    fingertips=tuple(Fingertip(n, f"{f}_ds", (-0.0013, -0.045, 0.0145)) for n, f in _FINGERS)
    + (Fingertip("thumb", "th_ds", (-0.0013, -0.057, -0.0145)),),
    contact_links=_contacts(),
    palm_normal=(0.0, 0.0, -1.0),
    approach_direction=(0.0, 0.0, -1.0),
    open_pose={},
    kp=3.0,  # the menagerie model's position gain
    kv=0.01,
    surface_points=2048,
    # leap-v1: 40 mm objects pass 4-5 %, the 110 mm sphere 7 %, the 121 mm-thick piggybank none;
    # the hand is about the Allegro's size, so it gets the Allegro's range
    graspable_extent=GraspableExtent(min_longest=0.04, max_longest=0.30, max_shortest=0.14),
    extra="leap",
)

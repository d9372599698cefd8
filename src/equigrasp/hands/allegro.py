"""Allegro hand, right (16 joints), from the URDF in ``example-robot-data``.

Root link ``palm_link``. In the root frame at zero joints: fingers point along +z, the palm
faces +x (fingers flex toward +x), the thumb sticks out along +y; finger 0 (``joint_0.0`` ..)
is the index, 1 the middle, 2 the ring, 3 (``joint_12.0`` ..) the thumb. Every phalanx frame
has its pad on +x. Collision geometry is the URDF's boxes and fingertip spheres.
"""

from __future__ import annotations

import mujoco

from equigrasp._assets import asset_path
from equigrasp.hands.spec import ContactLink, Fingertip, GraspableExtent, HandSpec
from equigrasp.hands.urdf import load_urdf_hand

ROOT = "palm_link"
_MODEL = "cmeel.prefix/share/example-robot-data/robots/allegro_hand_description/urdf/allegro_right_hand.urdf"
_FINGERS = (("index", 0), ("middle", 1), ("ring", 2), ("thumb", 3))


def load() -> mujoco.MjSpec:
    """The hand alone, root at the identity (see :func:`equigrasp.hands.urdf.load_urdf_hand`)."""
    path = asset_path("example-robot-data", _MODEL, extra="allegro")
    return load_urdf_hand(path, {"example-robot-data": path.parents[3]})


def _contacts() -> tuple[ContactLink, ...]:
    links = []
    for _, k in _FINGERS:
        links += [ContactLink(f"link_{4 * k + 2}.0", (1.0, 0.0, 0.0), 16),
                  ContactLink(f"link_{4 * k + 3}.0", (1.0, 0.0, 0.0), 16),
                  ContactLink(f"link_{4 * k + 3}.0_tip", (1.0, 0.0, 0.0), 16)]
    return (*links, ContactLink("palm_link", (1.0, 0.0, 0.0), 48))


SPEC = HandSpec(
    name="allegro",
    load=load,
    root_body=ROOT,
    palm_link=ROOT,
    # on the tip sphere's axis, 5 mm short of its end (the sphere has radius 0.012)
    fingertips=tuple(Fingertip(n, f"link_{4 * k + 3}.0_tip", (0.0, 0.0, 0.007)) for n, k in _FINGERS),
    contact_links=_contacts(),
    palm_normal=(1.0, 0.0, 0.0),
    approach_direction=(1.0, 0.0, 0.0),
    open_pose={},  # zeros, clipped: joint_12.0 (thumb rotation) starts at its lower limit 0.263
    kp=3.0,
    kv=0.1,
    # the URDF's damping (3-10 N m s/rad) and friction (5-12 N m) exceed what its motors can
    # drive (under 1 N m); simulation uses small values instead
    joint_damping=0.1,
    joint_frictionloss=0.01,
    surface_points=2048,
    # allegro-v1: 40 mm objects pass 6-9 % of candidates, the 110 mm sphere 19 %, the 121 mm-thick
    # piggybank none; longest extents above the 210 mm of the v1 objects are not measured
    graspable_extent=GraspableExtent(min_longest=0.04, max_longest=0.30, max_shortest=0.14),
    extra="allegro",
)

"""What a hand module declares: where its model lives and the few facts a model file lacks.

A :class:`HandSpec` is plain data. :class:`~equigrasp.hands.model.HandModel` turns it into
kinematics, surface points and collision primitives; :mod:`equigrasp.hands.sim` turns it into
a MuJoCo simulation model. All vectors are in the frame of the link they name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import mujoco


@dataclass(frozen=True)
class Fingertip:
    """A fingertip frame: the frame of ``link`` moved by ``offset`` (link frame, metres)."""

    name: str
    link: str
    offset: tuple[float, float, float]


@dataclass(frozen=True)
class ContactLink:
    """A link whose pad may touch the object.

    Args:
        link: body name.
        pad_direction: unit-ish vector in the link frame pointing out of the pad (palmar side).
        count: number of contact candidates kept on this link.
    """

    link: str
    pad_direction: tuple[float, float, float]
    count: int = 16


@dataclass(frozen=True)
class ActuatorGroup:
    """Joints driven by one position actuator.

    One joint: a position actuator on that joint. Several joints: they are tied equal by joint
    equality constraints and the actuator drives a fixed tendon whose length is their mean, so
    its target is the mean of the grasp's values for these joints.
    """

    joints: tuple[str, ...]


@dataclass(frozen=True)
class GraspableExtent:
    """The object sizes a hand can plausibly hold, on an object's axis-aligned extents (m).

    An object is in range when its longest extent lies in [``min_longest``, ``max_longest``]
    and its shortest extent is at most ``max_shortest`` (some direction the hand can close
    across). Dataset builds (``equigrasp synth``) keep only objects in range.
    """

    min_longest: float
    max_longest: float
    max_shortest: float

    def __post_init__(self) -> None:
        if not 0 < self.min_longest <= self.max_longest or not 0 < self.max_shortest:
            raise ValueError(f"GraspableExtent needs 0 < min_longest <= max_longest and max_shortest > 0, got {self}")

    def why_not(self, extents) -> str | None:
        """None when ``extents`` (3,) (m) are in range, else the rule broken and the value, e.g.
        ``"longest extent < 40 mm (32 mm)"``."""
        longest, shortest = float(max(extents)), float(min(extents))
        if longest < self.min_longest - 1e-9:
            return _broken("longest extent <", self.min_longest, longest)
        if longest > self.max_longest + 1e-9:
            return _broken("longest extent >", self.max_longest, longest)
        if shortest > self.max_shortest + 1e-9:
            return _broken("shortest extent >", self.max_shortest, shortest)
        return None


def _broken(rule: str, limit: float, value: float) -> str:
    return f"{rule} {1000 * limit:.0f} mm ({1000 * value:.0f} mm)"


@dataclass(frozen=True)
class HandSpec:
    """Declaration of one hand.

    Args:
        name: registry name, e.g. ``"shadow"``.
        load: returns a fresh :class:`mujoco.MjSpec` of the hand alone, root body a child of the
            world at the identity pose (see :func:`equigrasp.hands.mjcf.load_mjcf_hand`).
        root_body: name of the root body; grasp poses are poses of this body.
        palm_link: the link carrying the palm (its contact candidates are the palm's).
        fingertips: fingertip frames in a fixed order.
        contact_links: links carrying contact candidates, in a fixed order.
        palm_normal: unit vector in the root frame out of the palm toward grasped objects.
        approach_direction: unit vector in the root frame along which the hand moves toward an
            object.
        open_pose: joint name -> value of the canonical open pose; other joints take 0; every
            value is clipped into the joint's limits.
        actuator_groups: joints sharing one actuator; joints not named get their own actuator.
        kp: position gain of every actuator (N m / rad, or N / m for slides).
        kv: damping gain of every actuator.
        force_limit: actuator force limit (N m or N); None leaves it unlimited.
        joint_damping, joint_frictionloss: replace the model file's joint damping / friction
            loss in simulation (None keeps the file's values).
        surface_points: total number of surface points, split over links by visual area.
        surface_weights: link name -> factor on its visual area in that split (default 1), e.g.
            to spend few points on a forearm that grasps rarely touch.
        graspable_extent: the object sizes the hand can plausibly hold (None: any), used by
            dataset builds to choose objects and scaled instances.
        extra: pip extra that installs the assets (None: default install).
        benchmark_geometry: file in ``equigrasp/hands/assets`` holding the collision geometry
            DexGraspBench simulates for this hand, used by shake tests with
            ``hand_geometry="benchmark"`` (:mod:`equigrasp.hands.benchmark_geometry`); None:
            the hand has none and such tests keep its primitives.
    """

    name: str
    load: Callable[[], mujoco.MjSpec]
    root_body: str
    palm_link: str
    fingertips: tuple[Fingertip, ...]
    contact_links: tuple[ContactLink, ...]
    palm_normal: tuple[float, float, float]
    approach_direction: tuple[float, float, float]
    open_pose: dict[str, float] = field(default_factory=dict)
    actuator_groups: tuple[ActuatorGroup, ...] = ()
    kp: float = 5.0
    kv: float = 0.1
    force_limit: float | None = None
    joint_damping: float | None = None
    joint_frictionloss: float | None = None
    surface_points: int = 2048
    surface_weights: dict[str, float] = field(default_factory=dict)
    graspable_extent: GraspableExtent | None = None
    extra: str | None = None
    benchmark_geometry: str | None = None

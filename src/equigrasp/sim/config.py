"""Settings of the shake test, gathered in one frozen dataclass, and the two named presets.

Every number the judge uses lives in :class:`ShakeConfig`; ``docs/evaluation.md`` explains each
choice. ``get_preset("default")`` is equigrasp's own protocol; ``get_preset("dexgraspbench")``
follows DexGraspBench's published force-closure test (BODex authors, MuJoCo) as closely as the
hand models allow, so figures can be compared with that family.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass

from equigrasp.errors import InvalidInputError, UnknownNameError, require_int

INTEGRATORS = ("euler", "implicit", "implicitfast", "rk4")
CONES = ("pyramidal", "elliptic")
PENETRATION_POSES = ("grasp", "pregrasp")
HAND_GEOMETRIES = ("primitives", "benchmark")
TRACKED_POINTS = ("com", "origin")

# The six push directions, unit vectors in the OBJECT frame, in the order results are reported.
DIRECTIONS: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("+x", (1.0, 0.0, 0.0)), ("-x", (-1.0, 0.0, 0.0)),
    ("+y", (0.0, 1.0, 0.0)), ("-y", (0.0, -1.0, 0.0)),
    ("+z", (0.0, 0.0, 1.0)), ("-z", (0.0, 0.0, -1.0)),
)


@dataclass(frozen=True)
class ShakeConfig:
    """All settings of the shake test (SI units: m, rad, s, kg, N).

    Solver (scene-wide MuJoCo options; gravity is always off):
        timestep: integration step (s).
        integrator: one of ``INTEGRATORS``.
        cone: friction cone, ``"elliptic"`` or ``"pyramidal"``.
        impratio: ratio of frictional to normal constraint impedance (>1 means less slip).
        noslip_iterations: post-solve no-slip sweeps (0 disables; costs time, removes creep).

    Contact (written onto every object geom and every colliding hand geom):
        friction: (sliding, torsional, rolling) coefficients.
        condim: contact dimensionality, 3 (sliding only), 4 (+ torsion) or 6 (+ rolling).
        solref, solimp: MuJoCo contact softness; None keeps the model file's values.
        contact_on_object: write solref / solimp on the object's geoms too; False leaves them at
            MuJoCo's defaults, so hand-object contacts take the average of the two (DexGraspBench
            sets them on the hand's geoms only).

    Object:
        object_mass: total mass (kg); None derives it from ``object_density``.
        object_density: kg / m^3, used when ``object_mass`` is None.

    Hand actuators (None keeps the hand's own value from its HandSpec):
        actuator_kp, actuator_kv: position gain and damping of every joint actuator.
        actuator_force_limit: symmetric force / torque limit of every actuator.
        clamp_targets: clamp actuator targets to the joint range (ctrlrange); False lets a
            squeeze target past a limit pull as it is (DexGraspBench's hand has no ctrlrange).
        joint_damping, joint_armature, joint_frictionloss: replace these on every hand joint;
            None keeps the hand's own.
        arm_collisions: the links between the root and the palm (Shadow's forearm and wrist)
            collide; False takes their geoms out of collision (DexGraspBench's Shadow has
            neither link).
        hand_geometry: what the hand collides with: ``"primitives"``, its fitted primitives (what
            synthesis optimises against), or ``"benchmark"``, the geometry DexGraspBench simulates
            where the hand declares one (``HandSpec.benchmark_geometry``; Shadow: MuJoCo
            Menagerie's collision geoms and link placement, :mod:`equigrasp.hands.benchmark_geometry`;
            other hands keep their primitives).

    Protocol:
        pregrasp_scale, squeeze_scale: the default pregrasp and squeeze targets, used when a
            grasp has none of its own: ``q_open + s * (q - q_open)``, with ``q_open`` the hand's
            canonical open pose (DexGraspBench's baseline is 0.9 q and 1.1 q with q_open = 0).
        close_time: seconds to move the joint targets from pregrasp to grasp.
        squeeze_time: seconds to move them from grasp to squeeze.
        ramp_stages: the targets move in this many equal steps per phase (held in between).
        hold_object: pin the object (weld to where it was placed) while the fingers close from
            the pregrasp to the grasp, releasing it for the squeeze; False leaves it free.
        push_acceleration: the push force is ``object mass * push_acceleration`` (N per kg).
        push_time: seconds the force is applied per direction.
        check_interval: seconds between checks of the object's pose during a push; a
            direction fails at the first check where a threshold is crossed.
        translation_threshold: a direction fails once the tracked point (``tracked_point``) has
            moved this far (m) from where it started (before closing).
        rotation_threshold: ... or once it has turned this much (rad, geodesic angle).
        tracked_point: ``"com"`` (the object's centre of mass) or ``"origin"`` (its frame origin,
            what DexGraspBench compares: the free joint's position).
        max_penetration: a grasp whose hand-object penetration exceeds this (m) fails without
            being simulated.
        reject_self_penetration: ... and so does one whose hand-hand penetration (self-collision
            contacts) exceeds it at the same pose (DexGraspBench checks both).
        penetration_pose: where that penetration is measured: ``"grasp"`` or ``"pregrasp"``.
        contact_distance: hand links within this distance (m) of the object at the grasp pose are
            counted as touching (reported, not judged).
    """

    name: str = "custom"
    timestep: float = 0.004
    integrator: str = "implicitfast"
    cone: str = "elliptic"
    impratio: float = 10.0
    noslip_iterations: int = 0
    friction: tuple[float, float, float] = (0.6, 0.02, 0.0001)
    condim: int = 4
    solref: tuple[float, float] | None = (0.005, 1.0)
    solimp: tuple[float, float, float] | None = (0.5, 0.99, 0.0001)
    contact_on_object: bool = True
    object_mass: float | None = None
    object_density: float = 400.0
    actuator_kp: float | None = None
    actuator_kv: float | None = None
    actuator_force_limit: float | None = None
    clamp_targets: bool = True
    joint_damping: float | None = None
    joint_armature: float | None = None
    joint_frictionloss: float | None = None
    arm_collisions: bool = True
    hand_geometry: str = "primitives"
    pregrasp_scale: float = 0.9
    squeeze_scale: float = 1.1
    close_time: float = 0.4
    squeeze_time: float = 0.4
    ramp_stages: int = 10
    hold_object: bool = True
    push_acceleration: float = 9.81
    push_time: float = 1.0
    check_interval: float = 0.1
    translation_threshold: float = 0.02
    rotation_threshold: float = math.radians(15.0)
    tracked_point: str = "com"
    max_penetration: float = 0.01
    reject_self_penetration: bool = False
    penetration_pose: str = "grasp"
    contact_distance: float = 0.002

    def __post_init__(self) -> None:
        _choice("integrator", self.integrator, INTEGRATORS)
        _choice("cone", self.cone, CONES)
        _choice("penetration_pose", self.penetration_pose, PENETRATION_POSES)
        _choice("tracked_point", self.tracked_point, TRACKED_POINTS)
        _choice("hand_geometry", self.hand_geometry, HAND_GEOMETRIES)
        for field in ("timestep", "push_time", "check_interval", "translation_threshold",
                      "rotation_threshold", "object_density", "push_acceleration", "impratio"):
            _positive(field, getattr(self, field))
        for field in ("close_time", "squeeze_time", "max_penetration", "contact_distance"):
            if not getattr(self, field) >= 0:
                raise InvalidInputError(f"ShakeConfig.{field}={getattr(self, field)!r} must be >= 0")
        for field in ("object_mass", "actuator_kp", "actuator_force_limit"):
            value = getattr(self, field)
            if value is not None and not value > 0:
                raise InvalidInputError(f"ShakeConfig.{field}={value!r} must be > 0 or None")
        for field in ("actuator_kv", "joint_damping", "joint_armature", "joint_frictionloss"):
            value = getattr(self, field)
            if value is not None and not value >= 0:
                raise InvalidInputError(f"ShakeConfig.{field}={value!r} must be >= 0 or None")
        if self.condim not in (3, 4, 6):
            raise InvalidInputError(f"ShakeConfig.condim={self.condim!r}; use 3, 4 or 6")
        if len(self.friction) != 3 or min(self.friction) < 0:
            raise InvalidInputError(f"ShakeConfig.friction={self.friction!r} must be 3 values >= 0 "
                                    "(sliding, torsional, rolling)")
        require_int(self.ramp_stages, "ShakeConfig.ramp_stages")
        require_int(self.noslip_iterations, "ShakeConfig.noslip_iterations", 0)
        if not 0 < self.pregrasp_scale <= 1 <= self.squeeze_scale:
            raise InvalidInputError(
                f"ShakeConfig needs 0 < pregrasp_scale <= 1 <= squeeze_scale, got "
                f"{self.pregrasp_scale} and {self.squeeze_scale}")
        if self.check_interval > self.push_time:
            raise InvalidInputError(f"ShakeConfig.check_interval={self.check_interval} exceeds "
                                    f"push_time={self.push_time}")

    # derived step counts: every phase is a whole number of time steps
    @property
    def close_steps(self) -> int:
        """Time steps of the pregrasp -> grasp phase."""
        return _steps(self.close_time, self.timestep)

    @property
    def squeeze_steps(self) -> int:
        """Time steps of the grasp -> squeeze phase."""
        return _steps(self.squeeze_time, self.timestep)

    @property
    def check_steps(self) -> int:
        """Time steps between two pose checks during a push (at least 1)."""
        return max(1, _steps(self.check_interval, self.timestep))

    @property
    def push_checks(self) -> int:
        """Number of pose checks per push; the push lasts ``push_checks * check_steps`` steps."""
        return max(1, math.ceil(_steps(self.push_time, self.timestep) / self.check_steps))

    def replace(self, **changes) -> ShakeConfig:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


def _steps(seconds: float, timestep: float) -> int:
    return round(seconds / timestep)


def _choice(field: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise InvalidInputError(f"ShakeConfig.{field}={value!r}; allowed: {', '.join(allowed)}")


def _positive(field: str, value: float) -> None:
    if not value > 0:
        raise InvalidInputError(f"ShakeConfig.{field}={value!r} must be > 0")


PRESETS: dict[str, ShakeConfig] = {
    "default": ShakeConfig(name="default"),
    "dexgraspbench": ShakeConfig(
        name="dexgraspbench",
        timestep=0.004, integrator="implicitfast", cone="elliptic", impratio=10.0,
        noslip_iterations=2, friction=(0.6, 0.02, 0.0001), condim=4,
        solref=(0.005, 1.0), solimp=(0.5, 0.99, 0.0001), contact_on_object=False,
        object_mass=0.1, actuator_kp=None, actuator_kv=0.0, actuator_force_limit=3.0,
        clamp_targets=False, joint_damping=0.05, joint_armature=0.0002, joint_frictionloss=0.01,
        arm_collisions=False, hand_geometry="benchmark",
        pregrasp_scale=0.9, squeeze_scale=1.1, close_time=0.4, squeeze_time=0.4, ramp_stages=10,
        hold_object=False, push_acceleration=10.0, push_time=2.0, check_interval=0.2,
        translation_threshold=0.05, rotation_threshold=math.radians(15.0), tracked_point="origin",
        max_penetration=0.01, reject_self_penetration=True, penetration_pose="pregrasp",
        contact_distance=0.002,
    ),
}


def preset_names() -> tuple[str, ...]:
    """Names of the built-in presets, ``"default"`` first."""
    return tuple(PRESETS)


def get_preset(config: str | ShakeConfig = "default") -> ShakeConfig:
    """The preset called ``config`` (a :class:`ShakeConfig` is returned as is)."""
    if isinstance(config, ShakeConfig):
        return config
    if config not in PRESETS:
        raise UnknownNameError(f"unknown shake-test preset {config!r}; presets: {', '.join(PRESETS)}")
    return PRESETS[config]


# Raise when the shake test's code changes a verdict without a change of ShakeConfig (records of
# earlier labels then read as stale, :func:`stale_fields`).
PROTOCOL_VERSION = 1


def preset_record(config: str | ShakeConfig = "default") -> dict:
    """The identity of a preset, stored beside the verdicts it made (JSON-ready): ``name``, every
    field's value (``config``), ``protocol`` (:data:`PROTOCOL_VERSION`) and ``sha``, 12 hex digits
    of the SHA-256 of the rest (a short tag; :func:`stale_fields` is the test of staleness)."""
    config = get_preset(config)
    fields = json.loads(json.dumps(dataclasses.asdict(config)))  # tuples -> lists, as stored
    body = {"name": config.name, "protocol": PROTOCOL_VERSION, "config": fields}
    sha = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:12]
    return body | {"sha": sha}


def stale_fields(record: dict | None, config: str | ShakeConfig) -> tuple[str, ...]:
    """Why verdicts recorded with ``record`` (:func:`preset_record`) are not what ``config`` gives
    now: the names of the fields that differ, ``"protocol"`` for another protocol version, or
    ``("unrecorded",)`` for no record; empty when they are current.

    A field the record lacks (added to :class:`ShakeConfig` later) counts as its default: new
    fields default to the old behaviour, so a preset that keeps the default is unchanged by them."""
    if not isinstance(record, dict) or not isinstance(record.get("config"), dict):
        return ("unrecorded",)
    current = preset_record(config)
    defaults = json.loads(json.dumps(dataclasses.asdict(ShakeConfig(name=current["name"]))))
    stored = defaults | record["config"]
    changed = tuple(k for k in current["config"] if stored.get(k) != current["config"][k])
    changed += tuple(sorted(set(stored) - set(current["config"])))  # a field since removed
    return changed + (("protocol",) if record.get("protocol") != PROTOCOL_VERSION else ())

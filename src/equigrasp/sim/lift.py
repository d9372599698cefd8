"""Gravity-on lift-and-shake test of parallel-jaw (Panda) grasps, in the spirit of ACRONYM.

The shared judge (:mod:`equigrasp.sim.shake`) turns gravity off and pushes the object; this
test instead picks the object up: gravity acts on it, the fingers close with a constant force
until they stall on it, the hand lifts it and shakes it, and the grasp passes if the object is
still where it was between the fingers. Protocol (numbers from :class:`LiftConfig`):

1. Placement: gravity is world -z. The grasp ``T_object_root`` is put in the world at an
   orientation: ``"top_down"`` (approach along world -z, closing axis along world +x, as a pick
   from above), ``"object"`` (object frame = world frame) or ``"random"`` (a Haar-uniform object
   rotation per grasp); or the caller gives ``T_world_object``. Fingers at the grasp's pregrasp
   (open pose if it has none). Hand-object penetration there (MuJoCo contacts) deeper than
   ``max_penetration`` fails the grasp unsimulated (reason ``"penetration"``).
2. Closing: the object is pinned by the scene's ``object_hold`` weld; the finger actuator is a
   force source: each pad presses with ``grip_force`` once it stalls, and a damping term limits
   the free closing speed to about ``close_speed``. It runs for ``close_time``.
3. The object is released; ``settle_time`` still, then a lift of ``lift_height`` over
   ``lift_time`` (cosine profile, zero velocity at both ends), then ``shake_cycles`` rotation
   cycles of amplitude ``shake_angle`` about the hand's closing axis through the pad centre, then
   as many vertical translation cycles of amplitude ``shake_amplitude``, both at
   ``shake_frequency`` under a half-sine envelope (so the motion starts and ends at rest), then
   ``hold_time`` still.
4. Every ``check_interval`` the object's centre of mass in the hand root frame is compared with
   where it was at release; beyond ``max_displacement`` the grasp fails: ``"dropped"`` if the
   object no longer touches both fingers, else ``"slipped"``. Success: it never does.

The hand stands for a gravity-compensated arm: every hand body gets a constant force cancelling
its weight (``xfrc_applied``), and its root follows the mocap pose through the weld, stiffened to
a time constant of two time steps. The object's mass follows the judge's convention: the
``scene`` preset's ``object_mass`` or ``object_density`` (default preset: 400 kg/m^3).
Parallel-jaw geometry (closing axis, pad centre, pad extent, opening) is read from the hand's
collision primitives by :func:`pad_geometry`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import mujoco
import numpy as np
import torch

from equigrasp.errors import InvalidInputError, require_int
from equigrasp.hands.parallel_jaw import PadGeometry, pad_geometry, require_parallel_jaw
from equigrasp.hands.sim import WELD
from equigrasp.parallel import check_backend, parallel_map
from equigrasp.sim.config import PRESETS, get_preset
from equigrasp.sim.placement import check_grasp_arrays, hand_object_contacts, place
from equigrasp.sim.pool import grasp_tasks
from equigrasp.sim.scene import Scene, build_scene

ORIENTATIONS = ("top_down", "object", "random")
PHASES = ("settle", "lift", "shake_rotation", "shake_translation", "hold")
@dataclass(frozen=True)
class LiftConfig:
    """Settings of the lift-and-shake test (SI units: m, rad, s, N).

    Attributes:
        scene: shake-test preset whose solver, contact and object-mass settings the scene uses
            (its gravity-off push protocol is not used).
        gravity: magnitude of gravity along world -z (m/s^2).
        orientation: where grasps are put in the world, one of ``ORIENTATIONS`` (module notes).
        grip_force: force each pad presses with once the fingers stall (N). The Franka Hand is
            rated 70 N continuous; 20 N holds 2.4 kg at friction 0.6.
        close_speed: free closing speed of each finger (m/s), about that of the real gripper.
        close_time: seconds the fingers close for, the object pinned (0.04 m at 0.1 m/s: 0.4 s).
        settle_time: seconds still after the release.
        lift_height, lift_time: rise (m) and its duration (s); peak acceleration
            ``lift_height / 2 * (pi / lift_time)^2`` (0.74 m/s^2 by default).
        shake_angle: rotation amplitude (rad) about the closing axis through the pad centre.
        shake_amplitude: vertical translation amplitude (m).
        shake_frequency: oscillation frequency of both shakes (Hz); the translation peaks at
            about ``shake_amplitude * (2 pi f)^2`` (3.2 m/s^2 by default).
        shake_cycles: cycles of each shake.
        hold_time: seconds still at the end.
        check_interval: seconds between checks of the object's pose in the hand.
        max_displacement: the grasp fails once the object's centre of mass has moved this far
            (m) in the hand root frame since the release.
        max_penetration: hand-object penetration (m) at the pregrasp above which the grasp fails
            unsimulated.
    """

    scene: str = "default"
    gravity: float = 9.81
    orientation: str = "top_down"
    grip_force: float = 20.0
    close_speed: float = 0.1
    close_time: float = 0.6
    settle_time: float = 0.2
    lift_height: float = 0.15
    lift_time: float = 1.0
    shake_angle: float = math.radians(20.0)
    shake_amplitude: float = 0.02
    shake_frequency: float = 2.0
    shake_cycles: int = 3
    hold_time: float = 0.3
    check_interval: float = 0.04
    max_displacement: float = 0.02
    max_penetration: float = 0.005

    def __post_init__(self) -> None:
        if self.scene not in PRESETS:
            raise InvalidInputError(f"LiftConfig.scene={self.scene!r}; presets: {', '.join(PRESETS)}")
        if self.orientation not in ORIENTATIONS:
            raise InvalidInputError(f"LiftConfig.orientation={self.orientation!r}; allowed: {', '.join(ORIENTATIONS)}")
        for name in ("gravity", "grip_force", "close_speed", "close_time", "lift_time", "shake_frequency",
                     "check_interval", "max_displacement"):
            if not getattr(self, name) > 0:
                raise InvalidInputError(f"LiftConfig.{name}={getattr(self, name)!r} must be > 0")
        for name in ("settle_time", "lift_height", "shake_angle", "shake_amplitude", "hold_time", "max_penetration"):
            if not getattr(self, name) >= 0:
                raise InvalidInputError(f"LiftConfig.{name}={getattr(self, name)!r} must be >= 0")
        require_int(self.shake_cycles, "LiftConfig.shake_cycles", minimum=0)

    @property
    def shake_time(self) -> float:
        """Seconds of each shake."""
        return self.shake_cycles / self.shake_frequency

    def replace(self, **changes) -> LiftConfig:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class LiftResult:
    """Outcome of the lift-and-shake test for one grasp.

    Attributes:
        success: the object stayed in the hand to the end.
        reason: ``"passed"``, ``"penetration"`` (rejected unsimulated), ``"slipped"`` (moved too far
            in the hand, still touching both fingers) or ``"dropped"`` (lost one finger or both).
        phase: where the verdict fell: ``"placement"``, one of ``PHASES``, or ``"done"``.
        penetration: hand-object penetration at the pregrasp (m).
        displacement: object centre-of-mass motion in the hand root frame since the release (m),
            at the last check (NaN when not simulated).
        rotation: the object's rotation in the hand since the release (rad), same check.
        time_held: simulated seconds from the release to the verdict.
        grip_width: gap between the pad faces when closing ended (m; NaN when not simulated).
    """

    success: bool
    reason: str
    phase: str
    penetration: float
    displacement: float
    rotation: float
    time_held: float
    grip_width: float

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class LiftScene:
    """A shake-test scene turned into the lift scene: gravity on, the finger actuator a force
    source, the hand weld stiffened. Plain data, pickles to worker processes.

    Attributes:
        scene: the underlying :class:`~equigrasp.sim.scene.Scene` (its model is modified).
        config: the lift settings.
        pads: the hand's :class:`PadGeometry`.
        root_body: body id of the hand root. finger_bodies: (2,) body ids of the fingertip links.
        hand_bodies: (L,) body ids of the hand links (gravity-compensated).
    """

    scene: Scene
    config: LiftConfig
    pads: PadGeometry
    root_body: int
    finger_bodies: np.ndarray
    hand_bodies: np.ndarray


def build_lift_scene(hand, obj, config: LiftConfig = LiftConfig()) -> LiftScene:
    """The lift scene of ``hand`` (a parallel-jaw HandModel) and ``obj`` (ObjectModel or id)."""
    pads = pad_geometry(hand)
    scene = build_scene(hand, obj, get_preset(config.scene))
    model = scene.model
    model.opt.gravity[:] = (0.0, 0.0, -config.gravity)
    weld = model.equality(WELD).id
    model.eq_solref[weld] = (2.0 * model.opt.timestep, 1.0)
    for a, group in zip(scene.hand.actuators, scene.hand.actuator_joints):
        # force = ctrl - kv * (mean finger velocity); each finger of the group gets 1/len(group)
        model.actuator_gaintype[a] = mujoco.mjtGain.mjGAIN_FIXED
        model.actuator_gainprm[a, :3] = (1.0, 0.0, 0.0)
        model.actuator_biastype[a] = mujoco.mjtBias.mjBIAS_AFFINE
        model.actuator_biasprm[a, :3] = (0.0, 0.0, -len(group) * config.grip_force / config.close_speed)
        model.actuator_ctrllimited[a] = 0
        model.actuator_forcelimited[a] = 0
    fingers = np.array([model.body(t.link).id for t in hand.spec.fingertips])
    return LiftScene(scene=scene, config=config, pads=pads, root_body=model.body(hand.root_body).id,
                     finger_bodies=fingers, hand_bodies=np.asarray(scene.hand.link_bodies))


class LiftTest:
    """The lift-and-shake test for one :class:`LiftScene`; holds one reusable MjData.

    Every call starts from a reset, so results do not depend on earlier calls. Not thread-safe
    (the penetration check briefly raises geom margins in the shared model).
    """

    def __init__(self, lift_scene: LiftScene):
        self.lift = lift_scene
        self._data = mujoco.MjData(lift_scene.scene.model)
        self._weights = -np.outer(lift_scene.scene.model.body_mass[lift_scene.hand_bodies],
                                  lift_scene.scene.model.opt.gravity)  # (L, 3) forces cancelling the hand's weight

    def __call__(self, T_object_root: np.ndarray, pregrasp_joints: np.ndarray | None,
                 T_world_object: np.ndarray) -> LiftResult:
        """Test one grasp: root pose (4, 4) in the object frame, pregrasp (K,) or None (open
        pose), and where the object is put in the world (4, 4; gravity is world -z)."""
        lift, data = self.lift, self._data
        scene, config = lift.scene, lift.config
        start = lift.pads.open_joints if pregrasp_joints is None else np.asarray(pregrasp_joints, np.float64)
        T_world_object = np.asarray(T_world_object, np.float64)
        check_grasp_arrays(scene, np.asarray(T_object_root), {"pregrasp_joints": start})
        check_grasp_arrays(scene, T_world_object, {}, pose_name="T_world_object")
        T_world_root = T_world_object @ np.asarray(T_object_root, np.float64)
        place(scene, data, T_world_object, T_world_root, start, start)
        penetration, _ = hand_object_contacts(scene, data, 0.0)
        nan = float("nan")
        if penetration > config.max_penetration:
            return LiftResult(False, "penetration", "placement", penetration, nan, nan, 0.0, nan)
        data.xfrc_applied[lift.hand_bodies, :3] = self._weights
        grip_width = self._close()
        reference = self._object_in_hand()
        motion = _motion_schedule(lift, T_world_root)
        steps = max(1, round(config.check_interval / scene.model.opt.timestep))
        moved = turned = 0.0
        for first in range(0, len(motion.phase), steps):
            for k in range(first, min(first + steps, len(motion.phase))):
                data.mocap_pos[scene.hand.mocap], data.mocap_quat[scene.hand.mocap] = motion.pos[k], motion.quat[k]
                mujoco.mj_step(scene.model, data)
            moved, turned = _relative_motion(reference, self._object_in_hand())
            if not moved < config.max_displacement:
                reason = "slipped" if all(self._touching()) else "dropped"
                held = (k + 1) * scene.model.opt.timestep
                return LiftResult(False, reason, PHASES[motion.phase[k]], penetration, moved, turned, held, grip_width)
        held = len(motion.phase) * scene.model.opt.timestep
        return LiftResult(True, "passed", "done", penetration, moved, turned, held, grip_width)

    def _close(self) -> float:
        """Close the fingers with the grip force, object pinned; release it. Returns the pad gap."""
        lift, data = self.lift, self._data
        scene, model = lift.scene, lift.scene.model
        data.eq_active[scene.object_hold] = 1
        for a, group in zip(scene.hand.actuators, scene.hand.actuator_joints):
            data.ctrl[a] = -len(group) * lift.config.grip_force
        mujoco.mj_step(model, data, nstep=max(1, round(lift.config.close_time / model.opt.timestep)))
        data.eq_active[scene.object_hold] = 0
        mujoco.mj_forward(model, data)
        return float(lift.pads.gap_for_joints(data.qpos[scene.hand.joint_qpos]))

    def _object_in_hand(self) -> tuple[np.ndarray, np.ndarray]:
        """Object centre of mass (3,) and rotation (3, 3) in the hand root frame."""
        lift, data = self.lift, self._data
        R_root = data.xmat[lift.root_body].reshape(3, 3)
        body = lift.scene.object_body
        return (R_root.T @ (data.xipos[body] - data.xpos[lift.root_body]),
                R_root.T @ data.xmat[body].reshape(3, 3))

    def _touching(self) -> list[bool]:
        """Whether each finger is in contact with the object now."""
        lift, data, model = self.lift, self._data, self.lift.scene.model
        touching = [False] * len(lift.finger_bodies)
        for i in range(data.ncon):
            bodies = {int(model.geom_bodyid[data.contact[i].geom1]), int(model.geom_bodyid[data.contact[i].geom2])}
            if lift.scene.object_body in bodies:
                for f, finger in enumerate(lift.finger_bodies):
                    touching[f] |= int(finger) in bodies
        return touching


@dataclass(frozen=True)
class _Motion:
    """Mocap pose per time step after the release: pos (N, 3), quat (N, 4) wxyz, phase (N,)
    index into PHASES."""

    pos: np.ndarray
    quat: np.ndarray
    phase: np.ndarray


def _motion_schedule(lift: LiftScene, T_world_root: np.ndarray) -> _Motion:
    """The settle - lift - rotation shake - translation shake - hold trajectory of the root."""
    config, dt = lift.config, lift.scene.model.opt.timestep
    counts = [round(t / dt) for t in (config.settle_time, config.lift_time, config.shake_time,
                                      config.shake_time, config.hold_time)]
    phase = np.repeat(np.arange(len(PHASES)), counts)
    t = np.concatenate([np.arange(1, n + 1) * dt for n in counts])  # time within each phase
    height = np.full(len(t), config.lift_height)
    height[phase == 0] = 0.0
    lifting = phase == 1
    height[lifting] = config.lift_height * 0.5 * (1.0 - np.cos(np.pi * t[lifting] / config.lift_time))
    angle, bob = np.zeros(len(t)), np.zeros(len(t))
    for index, out, amplitude in ((2, angle, config.shake_angle), (3, bob, config.shake_amplitude)):
        s = t[phase == index]  # oscillation under a half-sine envelope: starts and ends at rest
        envelope = np.sin(np.pi * s / config.shake_time)
        out[phase == index] = amplitude * np.sin(2 * np.pi * config.shake_frequency * s) * envelope
    R0, p0 = T_world_root[:3, :3], T_world_root[:3, 3]
    centre = R0 @ lift.pads.centre + p0
    axis = R0 @ lift.pads.closing_axis
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(angle)[:, None, None] * K + (1 - np.cos(angle))[:, None, None] * (K @ K)  # Rodrigues
    pos = centre + (R @ (p0 - centre)) + np.outer(height + bob, [0.0, 0.0, 1.0])
    quat = np.zeros((len(t), 4))
    for k, Rk in enumerate(R @ R0):
        mujoco.mju_mat2Quat(quat[k], np.ascontiguousarray(Rk).ravel())
    return _Motion(pos=pos, quat=quat, phase=phase)


def _relative_motion(start, now) -> tuple[float, float]:
    """Distance (m) and geodesic angle (rad) between two (position, rotation) pairs."""
    chord = np.linalg.norm(now[1] - start[1]) / (2.0 * np.sqrt(2.0))
    return float(np.linalg.norm(now[0] - start[0])), float(2.0 * np.arcsin(min(1.0, chord)))


def placements(T_object_root: np.ndarray, config: LiftConfig, pads: PadGeometry, *,
               generator: torch.Generator | None = None) -> np.ndarray:
    """(B, 4, 4) T_world_object for grasps (B, 4, 4) under ``config.orientation``.

    ``"top_down"``: approach along world -z, closing axis along world +x, pad centre at the
    origin; ``"object"``: the identity; ``"random"``: Haar-uniform rotations (``generator`` required).
    """
    b = len(T_object_root)
    if config.orientation == "object":
        return np.tile(np.eye(4), (b, 1, 1))
    if config.orientation == "random":
        from equigrasp.geometry.so3 import random_rotation

        if not isinstance(generator, torch.Generator):
            raise InvalidInputError("LiftConfig.orientation='random' needs generator=torch.Generator; "
                                    "pass e.g. torch.Generator().manual_seed(0)")
        out = np.tile(np.eye(4), (b, 1, 1))
        out[:, :3, :3] = random_rotation(b, generator=generator, dtype=torch.float64).numpy()
        return out
    world = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]).T  # images of closing, approach, binormal
    T_world_root = np.eye(4)
    T_world_root[:3, :3] = world @ pads.basis.T
    T_world_root[:3, 3] = -T_world_root[:3, :3] @ pads.centre
    return T_world_root @ np.linalg.inv(T_object_root)


def lift_and_shake(grasps, obj, config: LiftConfig = LiftConfig(), *, hand=None, backend: str = "process",
                   workers: int | None = None, address: str | None = None,
                   T_world_object: np.ndarray | None = None, generator: torch.Generator | None = None,
                   progress: Callable[[int, int], None] | None = None) -> list[LiftResult]:
    """Lift-and-shake every grasp of ``grasps`` (a parallel-jaw :class:`~equigrasp.grasp.Grasp`).

    Args:
        grasps: B grasps on ``obj`` (object frame); their ``pregrasp_joints`` are where the
            fingers start (open pose where absent).
        obj: ObjectModel or built-in object id.
        config: the protocol (:class:`LiftConfig`).
        hand: HandModel (default ``get_hand(grasps.hand)``).
        backend, workers, address: as :func:`equigrasp.sim.judge_grasps` takes them
            (:func:`equigrasp.parallel.parallel_map`; default: a process pool over all CPUs, one
            worker runs in this process). Results do not depend on them.
        T_world_object: (4, 4) or (B, 4, 4) placements overriding ``config.orientation``.
        generator: for ``orientation="random"``.
        progress: called as ``progress(done, total)`` after each finished grasp.

    Returns:
        B :class:`LiftResult` in input order.
    """
    from equigrasp.hands import get_hand

    check_backend(backend, workers)
    hand = get_hand(grasps.hand) if hand is None else hand
    require_parallel_jaw(hand)
    lift = build_lift_scene(hand, obj, config)
    tasks = grasp_tasks(grasps, lift.scene)
    if not tasks:
        return []
    T = np.stack([task[0] for task in tasks])
    if T_world_object is None:
        placed = placements(T, config, lift.pads, generator=generator)
    else:
        placed = np.broadcast_to(np.asarray(T_world_object, np.float64), T.shape)
    jobs = [(task[0], task[2], placed[i]) for i, task in enumerate(tasks)]
    return parallel_map(_lift, jobs, setup=LiftTest, setup_args=(lift,), backend=backend, workers=workers,
                        address=address, progress=progress)


def _lift(test: LiftTest, job) -> LiftResult:
    return test(*job)

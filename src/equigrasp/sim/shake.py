"""The shake test: does a grasp hold its object against a push in each of six directions?

Protocol (numbers from the scene's :class:`~equigrasp.sim.config.ShakeConfig`; the reasons for
each are in ``docs/evaluation.md``):

1. Penetration: put the hand at the grasp (or pregrasp, per ``penetration_pose``) and read
   MuJoCo's hand-object contacts (and hand-hand ones, with ``reject_self_penetration``); deeper
   than ``max_penetration`` fails the grasp outright.
2. Closing, from a reset: object at rest at ``T_world_object``; hand root (and palm, for hands
   with a wrist) held by mocap welds at the grasp pose; fingers at the pregrasp. The joint
   targets move pregrasp -> grasp over ``close_time`` (the object pinned by a weld when
   ``hold_object``), then the object is free and they move grasp -> squeeze over
   ``squeeze_time``, in ``ramp_stages`` steps per phase.
3. Push, per direction d in (+x, -x, +y, -y, +z, -z) of the OBJECT frame: a force
   ``mass * push_acceleration`` along d at the object's centre of mass for ``push_time``,
   squeeze targets held. Every ``check_interval`` the object's pose is compared with its pose
   before closing; the direction fails at the first check where the centre of mass has moved
   ``translation_threshold`` or the object has turned ``rotation_threshold``.
4. Success = all six directions pass.

Each direction starts from a fresh reset in the protocol. Step 2 is the same for all six (the
force is applied only afterwards) and MuJoCo is deterministic, so it is simulated once and the
complete MjData after it (positions, velocities, actuator state, warm start, time) is copied
into each push with ``mj_copyData``: bit-for-bit what six separate runs would compute
(checked in the tests).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from equigrasp.sim.config import DIRECTIONS
from equigrasp.sim.placement import (
    check_grasp_arrays,
    hand_object_contacts,
    object_pose,
    place,
    pose_change,
    self_penetration,
)
from equigrasp.sim.scene import Scene


@dataclass(frozen=True)
class DirectionResult:
    """Outcome of one push.

    Attributes:
        direction: ``"+x"`` ... ``"-z"`` (object frame).
        passed: the object stayed within both thresholds at every check.
        displacement: distance (m) of the object's centre of mass from its start (before
            closing) at the last check made (the failing one, or the end of the push).
        rotation: geodesic angle (rad) turned since the start, at the same check.
        time: seconds of push simulated before the verdict.
    """

    direction: str
    passed: bool
    displacement: float
    rotation: float
    time: float


@dataclass(frozen=True)
class ShakeResult:
    """Outcome of the shake test for one grasp.

    Attributes:
        success: every direction passed (and the grasp was not rejected for penetration).
        reason: ``"passed"``, ``"penetration"`` (rejected before simulation) or ``"push"``.
        penetration: deepest hand-object penetration at the grasp pose (m).
        contact_links: hand links within ``contact_distance`` of the object at the grasp pose.
        closing_displacement, closing_rotation: object motion (m, rad) caused by closing and
            squeezing alone, before any push (NaN when not simulated).
        directions: the six :class:`DirectionResult` in ``DIRECTIONS`` order (NaN and
            ``passed=False`` when not simulated).
    """

    success: bool
    reason: str
    penetration: float
    contact_links: tuple[str, ...]
    closing_displacement: float
    closing_rotation: float
    directions: tuple[DirectionResult, ...]

    @property
    def passed(self) -> np.ndarray:
        """(6,) bool per direction."""
        return np.array([d.passed for d in self.directions])

    @property
    def displacements(self) -> np.ndarray:
        """(6,) metres per direction."""
        return np.array([d.displacement for d in self.directions])

    @property
    def rotations(self) -> np.ndarray:
        """(6,) radians per direction."""
        return np.array([d.rotation for d in self.directions])

    def to_dict(self) -> dict:
        """JSON-ready dict (NaN stays float NaN; callers writing strict JSON replace it)."""
        out = asdict(self)
        out["contact_links"] = list(self.contact_links)
        out["directions"] = [asdict(d) for d in self.directions]
        return out


class ShakeTest:
    """The judge for one scene; holds two reusable MjData buffers.

    Every call starts with ``mj_resetData``, so results do not depend on earlier calls. Not
    thread-safe (the penetration check briefly raises geom margins in the shared model): use
    one ShakeTest, and one Scene, per thread or process.

    Args:
        scene: from :func:`~equigrasp.sim.scene.build_scene`.
        share_closing: simulate closing and squeeze once and copy the state into each push
            (default); False re-simulates them from a reset before every direction, as the
            protocol is written. Both give bit-identical results; False is 1.5-2x slower and
            exists to check that claim.

    >>> judge = ShakeTest(build_scene("shadow", "primitives/cylinder_r030_h120"))
    >>> result = judge(T_object_root, joints)
    """

    def __init__(self, scene: Scene, *, share_closing: bool = True):
        self.scene = scene
        self.share_closing = share_closing
        self._data = mujoco.MjData(scene.model)
        self._push = mujoco.MjData(scene.model)

    def __call__(self, T_object_root: np.ndarray, joints: np.ndarray, *,
                 pregrasp_joints: np.ndarray | None = None, squeeze_joints: np.ndarray | None = None,
                 T_world_object: np.ndarray | None = None,
                 T_object_pregrasp_root: np.ndarray | None = None) -> ShakeResult:
        """Judge one grasp.

        Args:
            T_object_root: (4, 4) pose of the hand's root body in the object frame.
            joints: (K,) grasp joint angles, the hand's joint order.
            pregrasp_joints, squeeze_joints: (K,) the grasp's own targets; None uses the
                config's scales with the scene's :class:`~equigrasp.sim.targets.ClosingRule`.
            T_world_object: (4, 4) where the object (and with it the grasp) is put in the world;
                identity by default. Push directions follow the object frame.
            T_object_pregrasp_root: (4, 4) the root's pose at the pregrasp, where a grasp has
                its own (BODex's do); the root then moves from it to ``T_object_root`` while
                the fingers close, in the same stages (position linear, rotation slerped), as
                DexGraspBench moves it. None: the root stays at the grasp pose.
        """
        scene, config = self.scene, self.scene.config
        T_world_object = np.eye(4) if T_world_object is None else np.asarray(T_world_object, np.float64)
        T_object_root = np.asarray(T_object_root, np.float64)
        joints = np.asarray(joints, np.float64)
        check_grasp_arrays(scene, T_object_root, {"joints": joints, "pregrasp_joints": pregrasp_joints,
                                                  "squeeze_joints": squeeze_joints})
        check_grasp_arrays(scene, T_world_object, {}, pose_name="T_world_object")
        if T_object_pregrasp_root is not None:
            T_object_pregrasp_root = np.asarray(T_object_pregrasp_root, np.float64)
            check_grasp_arrays(scene, T_object_pregrasp_root, {}, pose_name="T_object_pregrasp_root")
        pregrasp = (scene.rule.targets(joints, config.pregrasp_scale) if pregrasp_joints is None
                    else np.asarray(pregrasp_joints, np.float64))
        squeeze = (scene.rule.targets(joints, config.squeeze_scale) if squeeze_joints is None
                   else np.asarray(squeeze_joints, np.float64))
        T_world_root = T_world_object @ T_object_root
        T_world_pre = T_world_root if T_object_pregrasp_root is None else T_world_object @ T_object_pregrasp_root

        data = self._data
        place(scene, data, T_world_object, T_world_root, joints, joints)
        penetration, links = hand_object_contacts(scene, data, config.contact_distance)
        judged = penetration
        if config.penetration_pose == "pregrasp":
            place(scene, data, T_world_object, T_world_pre, pregrasp, joints)
            judged, _ = hand_object_contacts(scene, data, 0.0)
        if config.reject_self_penetration:
            judged = max(judged, self_penetration(scene, data))
        if judged > config.max_penetration:
            return _rejected(penetration, links)

        def close() -> tuple:
            return self._close(T_world_object, T_world_root, T_world_pre, pregrasp, joints, squeeze)

        start, closing = close()
        force = scene.object_mass * config.push_acceleration
        directions = []
        for i, (name, d) in enumerate(DIRECTIONS):
            if i and not self.share_closing:
                start, closing = close()
            directions.append(self._push_one(name, force * T_world_object[:3, :3] @ np.array(d), start))
        directions = tuple(directions)
        success = all(d.passed for d in directions)
        return ShakeResult(success=success, reason="passed" if success else "push",
                           penetration=penetration, contact_links=links,
                           closing_displacement=closing[0], closing_rotation=closing[1],
                           directions=directions)

    def _close(self, T_world_object, T_world_root, T_world_pre, pregrasp, joints, squeeze):
        """Reset, place at the pregrasp, close to the grasp (object held if configured), release,
        squeeze. Returns the object's start pose and the (distance, angle) closing moved it."""
        scene, config, data = self.scene, self.scene.config, self._data
        place(scene, data, T_world_object, T_world_pre, pregrasp, joints)
        data.eq_active[scene.object_hold] = config.hold_object
        start = object_pose(scene, data)
        moving = T_world_pre is not T_world_root
        _ramp(scene, data, pregrasp, joints, config.close_steps,
              root=_RootPath(scene, data, T_world_pre, T_world_root) if moving else None)
        data.eq_active[scene.object_hold] = False
        _ramp(scene, data, joints, squeeze, config.squeeze_steps)
        mujoco.mj_kinematics(scene.model, data)
        return start, pose_change(start, object_pose(scene, data))

    def _push_one(self, name: str, force_world: np.ndarray, start) -> DirectionResult:
        scene, config, push = self.scene, self.scene.config, self._push
        mujoco.mj_copyData(push, scene.model, self._data)
        push.xfrc_applied[scene.object_body, :3] = force_world
        moved = turned = 0.0
        for check in range(1, config.push_checks + 1):
            mujoco.mj_step(scene.model, push, nstep=config.check_steps)
            mujoco.mj_kinematics(scene.model, push)
            moved, turned = pose_change(start, object_pose(scene, push))
            if not (moved < config.translation_threshold and turned < config.rotation_threshold):
                return DirectionResult(name, False, moved, turned, check * config.check_steps * config.timestep)
        return DirectionResult(name, True, moved, turned, config.push_checks * config.check_steps * config.timestep)


class _RootPath:
    """The root's (and palm mocap's) path from the pregrasp pose to the grasp pose: position
    linear, rotation slerped (DexGraspBench's ``interplote_pose``); the palm keeps its offset."""

    def __init__(self, scene: Scene, data: mujoco.MjData, T_start: np.ndarray, T_end: np.ndarray):
        self.scene, self.p0, self.p1 = scene, T_start[:3, 3], T_end[:3, 3]
        self.rotation = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T_start[:3, :3], T_end[:3, :3]])))
        if scene.palm_mocap >= 0:  # the palm's pose in the root frame, where place() put its mocap
            T_palm = np.eye(4)
            R_palm = np.zeros(9)
            mujoco.mju_quat2Mat(R_palm, data.mocap_quat[scene.palm_mocap])
            T_palm[:3, :3], T_palm[:3, 3] = R_palm.reshape(3, 3), data.mocap_pos[scene.palm_mocap]
            self.T_root_palm = np.linalg.inv(T_start) @ T_palm

    def set(self, data: mujoco.MjData, s: float) -> None:
        """Put the mocap bodies at fraction ``s`` of the path."""
        scene, T = self.scene, np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation([s]).as_matrix()[0], (1 - s) * self.p0 + s * self.p1
        data.mocap_pos[scene.hand.mocap], data.mocap_quat[scene.hand.mocap] = T[:3, 3], _quat(T[:3, :3])
        if scene.palm_mocap >= 0:
            T_palm = T @ self.T_root_palm
            data.mocap_pos[scene.palm_mocap], data.mocap_quat[scene.palm_mocap] = T_palm[:3, 3], _quat(T_palm[:3, :3])


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def _ramp(scene: Scene, data: mujoco.MjData, start: np.ndarray, end: np.ndarray, steps: int,
          root: _RootPath | None = None) -> None:
    """Move the joint targets from ``start`` to ``end`` in ``ramp_stages`` equal increments,
    each held for its share of ``steps`` time steps; with ``root``, the root's mocap moves along
    its path in the same stages."""
    stages = scene.config.ramp_stages
    bounds = np.round(np.linspace(0, steps, stages + 1)).astype(int)
    for i in range(stages):
        target = start + (end - start) * (i + 1) / stages
        data.ctrl[scene.hand.actuators] = scene.hand.ctrl_from_joints(target)
        if root is not None:
            root.set(data, (i + 1) / stages)
        if bounds[i + 1] > bounds[i]:
            mujoco.mj_step(scene.model, data, nstep=int(bounds[i + 1] - bounds[i]))


def _rejected(penetration: float, links: tuple[str, ...]) -> ShakeResult:
    nan = float("nan")
    directions = tuple(DirectionResult(name, False, nan, nan, 0.0) for name, _ in DIRECTIONS)
    return ShakeResult(success=False, reason="penetration", penetration=penetration, contact_links=links,
                       closing_displacement=nan, closing_rotation=nan, directions=directions)

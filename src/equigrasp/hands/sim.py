"""MuJoCo simulation model of a hand: position actuators, root welded to a mocap body.

Layout of :func:`simulation_spec`:

* the hand root body gets a free joint ``hand_root_free`` (qpos: xyz, wxyz quaternion) and is
  welded (equality ``hand_weld``, identity relative pose) to the mocap body ``hand_mocap``:
  setting the mocap pose moves the hand, and the weld holds it there;
* the model file's own actuators, tendons and equalities are removed; every joint gets a
  position actuator (``act_<joint>``) with ctrlrange = its joint range, except joints of a
  declared :class:`~equigrasp.hands.spec.ActuatorGroup`, which are tied equal by joint
  equalities and driven through one fixed tendon (their mean) by one actuator
  (``act_<first joint>``): Panda's two fingers. Shadow's J0/J1 coupling is not modelled
  (see :mod:`equigrasp.hands.shadow`);
* joint damping / friction loss are replaced where the hand declares values (Allegro);
* the hand collides with exactly the geometry of :attr:`HandModel.primitives
  <equigrasp.hands.model.HandModel.primitives>`: the model file's collision geoms are
  replaced by one geom per primitive (same kind, size, link and pose; named
  :func:`collision_geom_name`), which keeps the replaced geom's group, friction, condim,
  solref, solimp, priority (and solmix, on MuJoCo < 4.1, which removed it) but gets
  contype = conaffinity = 1 and margin = gap = 0,
  so MuJoCo's contact surface is the surface of the hand SDF. Visual meshes stay as they are
  (non-colliding). Body masses and inertias are frozen to the model file's values first;
* self-collision: the model file's contact pairs and excludes are dropped, and every pair of
  links with primitives that is not in :attr:`HandModel.self_collision_pairs` is excluded,
  so MuJoCo collides exactly the link pairs that the self-collision energy sees;
* other options of the model file are kept; gravity and the timestep are the scene's business;
* objects are added later with :func:`add_object_body` (a body with a free joint; the
  caller adds its geoms). A grasp ``T_object_root`` becomes the mocap pose
  ``T_world_object @ T_object_root``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from equigrasp.errors import InvalidInputError
from equigrasp.hands.collision import GEOM_TYPE
from equigrasp.hands.mjcf import subtree_bodies

MOCAP_BODY = "hand_mocap"
ROOT_JOINT = "hand_root_free"
WELD = "hand_weld"


def simulation_spec(hand, *, kp: float | None = None, kv: float | None = None,
                    force_limit: float | None = None) -> mujoco.MjSpec:
    """A fresh :class:`mujoco.MjSpec` of ``hand`` (a HandModel) ready for a scene.

    Args:
        kp, kv, force_limit: actuator gains and force limit; None takes the hand's defaults
            (:class:`~equigrasp.hands.spec.HandSpec`).
    """
    spec = hand.spec.load()
    for element in [*spec.actuators, *spec.tendons, *spec.equalities]:
        spec.delete(element)
    _override_joint_dynamics(spec, hand.spec.joint_damping, hand.spec.joint_frictionloss)
    _collide_with_primitives(spec, hand)
    _exclude_non_colliding_links(spec, hand)
    root = spec.body(hand.root_body)
    root.add_freejoint(name=ROOT_JOINT)
    spec.worldbody.add_body(name=MOCAP_BODY, mocap=True)
    weld = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                             name1=MOCAP_BODY, name2=hand.root_body, name=WELD)
    data = np.array(weld.data)
    data[:11] = [0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1]  # anchor, relative pose = identity, torquescale
    weld.data = data
    gains = (hand.spec.kp if kp is None else kp, hand.spec.kv if kv is None else kv,
             hand.spec.force_limit if force_limit is None else force_limit)
    for group in actuator_groups(hand):
        _add_actuator(spec, [hand.joint_names[j] for j in group], hand.joint_limits[group[0]].tolist(), *gains)
    return spec


def _override_joint_dynamics(spec: mujoco.MjSpec, damping: float | None, frictionloss: float | None) -> None:
    for joint in spec.joints:
        if damping is not None:
            joint.damping = np.array([damping, 0.0, 0.0])
        if frictionloss is not None:
            joint.frictionloss = frictionloss


def collision_geom_name(k: int) -> str:
    """Name of the simulation geom of primitive ``k`` (index into ``HandModel.primitives``)."""
    return f"hand_collision_{k}"


def _collide_with_primitives(spec: mujoco.MjSpec, hand) -> None:
    """Replace the hand's collision geoms by its primitives (see the module notes)."""
    model = hand.mj_model
    bodies = subtree_bodies(model, hand.root_body)
    for element in [*spec.pairs, *spec.excludes]:
        spec.delete(element)
    for b in bodies:
        body = spec.body(model.body(b).name)
        _freeze_inertia(body, model, b)
        for geom in [g for g in body.geoms if g.contype or g.conaffinity]:
            spec.delete(geom)
    for k, p in enumerate(hand.primitives):
        g, quat = p.geom, np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(p.T_link_primitive[:3, :3]).ravel())
        # MuJoCo 4.1 removed solmix (model field and spec attribute); where it exists, keep it
        solmix = {"solmix": float(model.geom_solmix[g])} if hasattr(model, "geom_solmix") else {}
        spec.body(hand.link_names[p.link]).add_geom(
            name=collision_geom_name(k), type=GEOM_TYPE[p.kind], size=np.asarray(p.size, float),
            pos=p.T_link_primitive[:3, 3], quat=quat, contype=1, conaffinity=1, margin=0.0, gap=0.0,
            group=int(model.geom_group[g]), condim=int(model.geom_condim[g]),
            friction=model.geom_friction[g], solref=model.geom_solref[g], solimp=model.geom_solimp[g],
            priority=int(model.geom_priority[g]), rgba=model.geom_rgba[g], **solmix)


def _freeze_inertia(body: mujoco.MjsBody, model: mujoco.MjModel, b: int) -> None:
    """Give ``body`` the compiled mass and inertia of body ``b``, so new geoms do not change them."""
    if body.explicitinertial:
        return
    body.explicitinertial = True
    body.mass, body.ipos, body.iquat = float(model.body_mass[b]), model.body_ipos[b], model.body_iquat[b]
    body.inertia = model.body_inertia[b]


def _exclude_non_colliding_links(spec: mujoco.MjSpec, hand) -> None:
    """Exclude every pair of links with primitives that is not a self-collision pair."""
    carriers = sorted({hand.link_names[p.link] for p in hand.primitives}, key=hand.link_names.index)
    colliding = {frozenset(pair) for pair in hand.self_collision_pairs}
    for i, a in enumerate(carriers):
        for b in carriers[i + 1:]:
            if frozenset((a, b)) not in colliding:
                spec.add_exclude(bodyname1=a, bodyname2=b)


def actuator_groups(hand) -> list[tuple[int, ...]]:
    """Joint indices (our order) driven by each actuator, in actuator order."""
    grouped = {}
    for group in hand.spec.actuator_groups:
        unknown = [n for n in group.joints if n not in hand.joint_names]
        if unknown:
            raise InvalidInputError(f"actuator group of {hand.name!r} names unknown joints {unknown}")
        idx = tuple(hand.joint_names.index(n) for n in group.joints)
        for j in idx:
            grouped[j] = idx
    seen, out = set(), []
    for j in range(hand.dof):
        g = grouped.get(j, (j,))
        if g not in seen:
            seen.add(g)
            out.append(g)
    return out


def _add_actuator(spec: mujoco.MjSpec, joints: list[str], ctrlrange: list[float],
                  kp: float, kv: float, force_limit: float | None) -> None:
    act = spec.add_actuator(name=f"act_{joints[0]}")
    if len(joints) == 1:
        act.trntype, act.target = mujoco.mjtTrn.mjTRN_JOINT, joints[0]
    else:
        tendon = spec.add_tendon(name=f"mean_{joints[0]}")
        for name in joints:
            tendon.wrap_joint(name, 1.0 / len(joints))
        for name in joints[1:]:
            spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                              name1=name, name2=joints[0], name=f"mirror_{name}")
        act.trntype, act.target = mujoco.mjtTrn.mjTRN_TENDON, tendon.name
    act.set_to_position(kp=kp, kv=kv)
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.ctrlrange = ctrlrange
    if force_limit is not None:
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-force_limit, force_limit]


def add_object_body(spec: mujoco.MjSpec, name: str = "object") -> mujoco.MjsBody:
    """Add a world-level body ``name`` with a free joint ``<name>_free``; add its geoms to it.

    Its frame is the object frame of the grasps; place it by writing that joint's qpos.
    """
    body = spec.worldbody.add_body(name=name)
    body.add_freejoint(name=f"{name}_free")
    return body


@dataclass(frozen=True)
class SimHand:
    """Where a hand lives in a compiled simulation model.

    Args:
        model: the compiled model.
        joint_qpos: (K,) qpos address of each joint, in the hand's joint order.
        joint_dof: (K,) dof address of each joint.
        root_qpos: qpos address of the root free joint (7 values: xyz, wxyz).
        root_dof: dof address of the root free joint (6 values).
        mocap: mocap index of ``hand_mocap``.
        actuators: (A,) actuator ids.
        actuator_joints: joint indices driven by each actuator (targets = their mean).
        link_bodies: (L,) body id of each link, in the hand's link order.
        collision_geoms: (G,) geom id of each primitive, in ``HandModel.primitives`` order.
    """

    model: mujoco.MjModel
    joint_qpos: np.ndarray
    joint_dof: np.ndarray
    root_qpos: int
    root_dof: int
    mocap: int
    actuators: np.ndarray
    actuator_joints: tuple[tuple[int, ...], ...]
    link_bodies: np.ndarray
    collision_geoms: np.ndarray

    def ctrl_from_joints(self, joints: np.ndarray) -> np.ndarray:
        """Actuator targets (..., A) from joint values (..., K)."""
        joints = np.asarray(joints, dtype=np.float64)
        return np.stack([joints[..., list(g)].mean(axis=-1) for g in self.actuator_joints], axis=-1)

    def set_state(self, data: mujoco.MjData, T_world_root: np.ndarray, joints: np.ndarray) -> None:
        """Put the hand at ``T_world_root`` (4, 4) with ``joints`` (K,): mocap, root joint,
        joint positions and actuator targets; velocities of the hand zeroed."""
        pos, quat = T_world_root[:3, 3], np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T_world_root[:3, :3], dtype=np.float64).ravel())
        data.mocap_pos[self.mocap], data.mocap_quat[self.mocap] = pos, quat
        data.qpos[self.root_qpos:self.root_qpos + 3] = pos
        data.qpos[self.root_qpos + 3:self.root_qpos + 7] = quat
        data.qpos[self.joint_qpos] = joints
        data.qvel[self.root_dof:self.root_dof + 6] = 0.0
        data.qvel[self.joint_dof] = 0.0
        data.ctrl[self.actuators] = self.ctrl_from_joints(joints)


def simulation_model(hand, spec: mujoco.MjSpec | None = None, **options) -> SimHand:
    """Compile ``spec`` (default: a fresh :func:`simulation_spec`) and index the hand in it."""
    spec = simulation_spec(hand, **options) if spec is None else spec
    model = spec.compile()
    groups = actuator_groups(hand)
    return SimHand(
        model=model,
        joint_qpos=np.array([model.joint(n).qposadr[0] for n in hand.joint_names]),
        joint_dof=np.array([model.joint(n).dofadr[0] for n in hand.joint_names]),
        root_qpos=int(model.joint(ROOT_JOINT).qposadr[0]),
        root_dof=int(model.joint(ROOT_JOINT).dofadr[0]),
        mocap=int(model.body_mocapid[model.body(MOCAP_BODY).id]),
        actuators=np.array([model.actuator(f"act_{hand.joint_names[g[0]]}").id for g in groups]),
        actuator_joints=tuple(groups),
        link_bodies=np.array([model.body(n).id for n in hand.link_names]),
        collision_geoms=np.array([model.geom(collision_geom_name(k)).id for k in range(len(hand.primitives))],
                                 dtype=np.int64),
    )

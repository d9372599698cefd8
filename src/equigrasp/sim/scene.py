"""The MuJoCo scene of the shake test: one hand (root welded to a mocap body) and one object.

:func:`build_scene` turns a :class:`~equigrasp.hands.HandModel` and an
:class:`~equigrasp.objects.ObjectModel` into a compiled model with the solver, contact and
actuator settings of a :class:`~equigrasp.sim.config.ShakeConfig`. The returned :class:`Scene`
is plain data (a compiled ``MjModel``, NumPy index arrays, no tensors), so it pickles and is
sent once to each worker process.

Layout: the hand as :func:`equigrasp.hands.sim.simulation_spec` builds it, plus a body
``object`` with a free joint whose frame is the object frame of the grasps, carrying one convex
mesh geom per part of :meth:`ObjectModel.convex_parts`. Gravity is off.

Hands with joints between the root body and the palm (Shadow's wrist, WRJ1 and WRJ0) get a
second mocap body ``palm_mocap`` welded to the palm link: the judge puts it at the palm's pose
in the grasp, so the wrist is held as rigidly as the root. Otherwise the wrist's position
servo (kp 5 N m/rad) would yield under the push and the object would move with the whole hand,
which says nothing about the grasp. DexGraspBench's Shadow has no wrist joints for the same
effect: its root is the palm.

A third mocap body ``object_mocap`` and a weld ``object_hold`` (inactive unless switched on in
``MjData.eq_active``) pin the object where it was placed: the default protocol holds the object
while the fingers close onto it (``ShakeConfig.hold_object``), and
:func:`~equigrasp.sim.closing.close_fingers` uses it to keep the object from being pushed away.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from equigrasp.errors import InvalidInputError
from equigrasp.hands.benchmark_geometry import apply_benchmark_geometry, load_benchmark_geometry
from equigrasp.hands.sim import SimHand, add_object_body, simulation_model
from equigrasp.sim.config import ShakeConfig, get_preset
from equigrasp.sim.targets import ClosingRule, closing_rule

OBJECT_BODY = "object"
PALM_MOCAP = "palm_mocap"
PALM_WELD = "palm_weld"
OBJECT_MOCAP = "object_mocap"
OBJECT_HOLD = "object_hold"
_ALL_GROUPS = (1 << 31) - 1  # object geoms collide with every hand geom that collides at all


@dataclass(frozen=True)
class Scene:
    """A compiled shake-test scene and where things live in it.

    Attributes:
        model: the compiled model (gravity off, the config's solver options).
        hand: index of the hand in ``model`` (mocap, joint and actuator addresses).
        config: the settings the scene was built with.
        hand_name, object_name: registry names / ids, for reports.
        joint_names: (K,) the hand's joint order.
        rule: the default pregrasp / squeeze rule of the hand (open pose, limits, arm joints,
            which are held at the grasp's values and never opened or squeezed).
        object_body: body id of the object.
        object_qpos: qpos address of the object's free joint (xyz, wxyz quaternion).
        object_dof: dof address of the object's free joint.
        object_geoms: (G,) geom ids of the object's convex parts.
        hand_geoms: (H,) geom ids of the hand's colliding geoms.
        object_mass: the object's mass in the model (kg).
        palm_body: body id of the palm link.
        palm_mocap: mocap index of ``palm_mocap``, or -1 when the hand has no arm joints.
        object_mocap: mocap index of ``object_mocap`` (put at the object's placed pose).
        object_hold: equality id of the weld ``object_mocap`` -> object, inactive by default.
    """

    model: mujoco.MjModel
    hand: SimHand
    config: ShakeConfig
    hand_name: str
    object_name: str
    joint_names: tuple[str, ...]
    rule: ClosingRule
    object_body: int
    object_qpos: int
    object_dof: int
    object_geoms: np.ndarray
    hand_geoms: np.ndarray
    object_mass: float
    palm_body: int
    palm_mocap: int
    object_mocap: int
    object_hold: int


def build_scene(hand, obj, config: str | ShakeConfig = "default") -> Scene:
    """Compile the shake-test scene of ``hand`` grasping ``obj``.

    Args:
        hand: a HandModel or a registered hand name.
        obj: an ObjectModel or a built-in object id (e.g. ``"primitives/cylinder_r030_h120"``).
        config: a preset name or a :class:`ShakeConfig`.
    """
    hand, obj, config = _resolve(hand, obj, config)
    parts = obj.convex_parts()
    if not parts:
        raise InvalidInputError(f"object {obj.name!r} has no convex parts to simulate")
    density = _density(parts, config)
    spec = hand.mujoco_spec(kp=config.actuator_kp, kv=config.actuator_kv,
                            force_limit=config.actuator_force_limit)
    _set_options(spec, config)
    _set_hand_dynamics(spec, hand, config)
    if config.hand_geometry == "benchmark" and hand.spec.benchmark_geometry:
        apply_benchmark_geometry(spec, hand, load_benchmark_geometry(hand.spec.benchmark_geometry))
    body = add_object_body(spec, OBJECT_BODY)
    for i, part in enumerate(parts):
        mesh = spec.add_mesh(name=f"object_part{i}")
        mesh.uservert = np.asarray(part.vertices, dtype=np.float32).ravel()
        mesh.userface = np.asarray(part.faces, dtype=np.int32).ravel()
        body.add_geom(name=f"object_part{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name,
                      density=density, contype=_ALL_GROUPS, conaffinity=_ALL_GROUPS)
    hand_bodies = set(_hand_bodies(spec, hand.root_body))
    arm = set() if config.arm_collisions else set(arm_links(hand))
    for geom in spec.geoms:
        on_object = geom.parent.name == OBJECT_BODY
        if geom.parent.name in arm:
            geom.contype = geom.conaffinity = 0
        elif on_object or (geom.parent.name in hand_bodies and (geom.contype or geom.conaffinity)):
            _set_contact(geom, config, on_object)
    rule = closing_rule(hand)
    if rule.arm_joints.size:
        _weld(spec, PALM_MOCAP, hand.spec.palm_link, PALM_WELD)
    hold = _weld(spec, OBJECT_MOCAP, OBJECT_BODY, OBJECT_HOLD)
    hold.active = False
    hold.solref = [2 * config.timestep, 1.0]
    sim = simulation_model(hand, spec)
    return _index(sim, hand, obj, config, rule)


def _resolve(hand, obj, config):
    from equigrasp.hands import get_hand
    from equigrasp.objects import load_object

    hand = get_hand(hand) if isinstance(hand, str) else hand
    obj = load_object(obj) if isinstance(obj, str) else obj
    return hand, obj, get_preset(config)


def _density(parts, config: ShakeConfig) -> float:
    """Geom density giving the configured mass (parts are summed, as MuJoCo sums their masses)."""
    if config.object_mass is None:
        return config.object_density
    volume = sum(mujoco_volume(p) for p in parts)
    if not volume > 0:
        raise InvalidInputError("object convex parts have zero volume; cannot give them a mass")
    return config.object_mass / volume


# mujoco_volume weighs a part at this density: at 1 kg/m^3 a sliver of a few mm^3 (CoACD makes
# them) has an inertia below MuJoCo's mjMINVAL (1e-15) and the probe body does not compile
_PROBE_DENSITY = 1e6


def mujoco_volume(part) -> float:
    """Volume MuJoCo assigns to a mesh geom (it uses the convex hull of the part)."""
    spec = mujoco.MjSpec()
    mesh = spec.add_mesh(name="part")
    mesh.uservert = np.asarray(part.vertices, dtype=np.float32).ravel()
    mesh.userface = np.asarray(part.faces, dtype=np.int32).ravel()
    body = spec.worldbody.add_body(name="b")
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="part", density=_PROBE_DENSITY)
    return float(spec.compile().body_mass[1]) / _PROBE_DENSITY


def _set_options(spec: mujoco.MjSpec, config: ShakeConfig) -> None:
    option = spec.option
    option.timestep = config.timestep
    option.gravity = [0.0, 0.0, 0.0]
    option.integrator = {"euler": mujoco.mjtIntegrator.mjINT_EULER,
                         "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
                         "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
                         "rk4": mujoco.mjtIntegrator.mjINT_RK4}[config.integrator]
    option.cone = (mujoco.mjtCone.mjCONE_ELLIPTIC if config.cone == "elliptic"
                   else mujoco.mjtCone.mjCONE_PYRAMIDAL)
    option.impratio = config.impratio
    option.noslip_iterations = config.noslip_iterations


def _set_hand_dynamics(spec: mujoco.MjSpec, hand, config: ShakeConfig) -> None:
    """The config's joint damping / armature / friction loss and target clamping on the hand."""
    for name in hand.joint_names:
        joint = spec.joint(name)
        if config.joint_damping is not None:
            joint.damping = np.array([config.joint_damping, 0.0, 0.0])
        if config.joint_armature is not None:
            joint.armature = config.joint_armature
        if config.joint_frictionloss is not None:
            joint.frictionloss = config.joint_frictionloss
    if not config.clamp_targets:
        for actuator in spec.actuators:
            actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE


def arm_links(hand) -> list[str]:
    """Names of the links from the root body down to the palm, the palm excluded (Shadow: the
    mount, forearm and wrist); none for hands whose root is the palm."""
    model = hand.mj_model
    root, body = model.body(hand.root_body).id, model.body(hand.spec.palm_link).id
    names = []
    while body != root and body > 0:
        body = int(model.body_parentid[body])
        names.append(model.body(body).name)
    return names


def _set_contact(geom: mujoco.MjsGeom, config: ShakeConfig, on_object: bool) -> None:
    geom.friction = list(config.friction)
    geom.condim = config.condim
    if on_object and not config.contact_on_object:
        return
    if config.solref is not None:
        geom.solref = list(config.solref)
    if config.solimp is not None:
        solimp = np.array(geom.solimp)
        solimp[:3] = config.solimp
        geom.solimp = solimp


def _weld(spec: mujoco.MjSpec, mocap: str, body: str, name: str) -> mujoco.MjsEquality:
    """A new mocap body ``mocap`` welded to ``body`` with the identity offset."""
    spec.worldbody.add_body(name=mocap, mocap=True)
    weld = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                             name1=mocap, name2=body, name=name)
    data = np.array(weld.data)
    data[:11] = [0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1]  # anchor, relative pose = identity, torquescale
    weld.data = data
    return weld


def _hand_bodies(spec: mujoco.MjSpec, root_body: str) -> list[str]:
    root = spec.body(root_body)
    names, stack = [], [root]
    while stack:
        body = stack.pop()
        names.append(body.name)
        stack.extend(body.bodies)
    return names


def _index(sim: SimHand, hand, obj, config: ShakeConfig, rule: ClosingRule) -> Scene:
    model = sim.model
    object_body = model.body(OBJECT_BODY).id
    hand_bodies = {int(b) for b in sim.link_bodies}
    geom_body = model.geom_bodyid
    colliding = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    object_geoms = np.flatnonzero(geom_body == object_body)
    hand_geoms = np.array([g for g in range(model.ngeom) if int(geom_body[g]) in hand_bodies and colliding[g]])
    joint = model.joint(f"{OBJECT_BODY}_free")
    return Scene(
        model=model, hand=sim, config=config, hand_name=hand.name, object_name=obj.name,
        joint_names=tuple(hand.joint_names), rule=rule,
        object_body=object_body, object_qpos=int(joint.qposadr[0]), object_dof=int(joint.dofadr[0]),
        object_geoms=object_geoms, hand_geoms=hand_geoms,
        object_mass=float(model.body_mass[object_body]),
        palm_body=model.body(hand.spec.palm_link).id,
        palm_mocap=int(model.body_mocapid[model.body(PALM_MOCAP).id]) if rule.arm_joints.size else -1,
        object_mocap=int(model.body_mocapid[model.body(OBJECT_MOCAP).id]),
        object_hold=model.equality(OBJECT_HOLD).id,
    )

"""The shake-test scene, its presets and the default pregrasp / squeeze rule."""

from __future__ import annotations

import math
import pickle

import mujoco
import numpy as np
import pytest
from extras import missing_hand_reason

from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.hands import get_hand
from equigrasp.sim import (
    ShakeConfig,
    build_scene,
    closing_rule,
    get_preset,
    preset_names,
)

BOX = "primitives/box_x060_y060_z060"


@pytest.fixture(scope="module")
def shadow():
    return get_hand("shadow")


def test_presets_are_named_and_validated():
    assert preset_names() == ("default", "dexgraspbench")
    bench = get_preset("dexgraspbench")
    assert (bench.timestep, bench.integrator, bench.cone, bench.impratio, bench.noslip_iterations) == \
        (0.004, "implicitfast", "elliptic", 10.0, 2)
    assert bench.friction[:2] == (0.6, 0.02) and bench.condim == 4 and bench.object_mass == 0.1
    assert (bench.push_acceleration, bench.push_time, bench.translation_threshold) == (10.0, 2.0, 0.05)
    assert bench.rotation_threshold == pytest.approx(math.radians(15))
    default = get_preset("default")
    assert (default.push_time, default.translation_threshold, default.max_penetration) == (1.0, 0.02, 0.01)
    assert default.push_checks * default.check_steps * default.timestep == pytest.approx(1.0)
    with pytest.raises(UnknownNameError, match="default, dexgraspbench"):
        get_preset("isaac")
    with pytest.raises(InvalidInputError, match="implicitfast"):
        ShakeConfig(integrator="verlet")
    with pytest.raises(InvalidInputError, match="pregrasp_scale"):
        default.replace(pregrasp_scale=1.2)
    with pytest.raises(InvalidInputError, match="condim"):
        default.replace(condim=5)


def test_scene_applies_the_config(shadow):
    scene = build_scene(shadow, BOX, "dexgraspbench")
    model = scene.model
    assert np.all(model.opt.gravity == 0)
    assert model.opt.timestep == 0.004 and model.opt.impratio == 10 and model.opt.noslip_iterations == 2
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert scene.object_mass == pytest.approx(0.1, rel=1e-9)
    for geom in [*scene.object_geoms, *scene.hand_geoms]:
        assert model.geom_friction[geom][:2].tolist() == pytest.approx([0.6, 0.02])
        assert model.geom_condim[geom] == 4
    # every colliding hand geom can touch the object
    for h in scene.hand_geoms:
        o = scene.object_geoms[0]
        assert (model.geom_contype[h] & model.geom_conaffinity[o]) or (model.geom_contype[o] & model.geom_conaffinity[h])
    assert np.all(model.actuator_forcerange[scene.hand.actuators] == [-3.0, 3.0])


def test_dexgraspbench_hand_and_contact_settings(shadow):
    """DexGraspBench's facts (its hand file and MjHO): object geoms keep MuJoCo's solref / solimp
    (hand-object contacts average them with the hand's), kv 0, no ctrlrange, the Menagerie joint
    dynamics, no forearm or wrist to collide with. The default preset keeps equigrasp's own."""
    bench, default = build_scene(shadow, BOX, "dexgraspbench"), build_scene(shadow, BOX, "default")
    o, h = bench.object_geoms[0], bench.hand_geoms[0]
    assert bench.model.geom_solref[o].tolist() == pytest.approx([0.02, 1.0])  # MuJoCo's default
    assert bench.model.geom_solimp[o][:3].tolist() == pytest.approx([0.9, 0.95, 0.001])
    assert bench.model.geom_solref[h].tolist() == pytest.approx([0.005, 1.0])
    assert default.model.geom_solref[default.object_geoms[0]].tolist() == pytest.approx([0.005, 1.0])
    acts = bench.hand.actuators
    assert np.all(bench.model.actuator_biasprm[acts, 2] == 0) and not np.any(bench.model.actuator_ctrllimited[acts])
    assert np.all(default.model.actuator_biasprm[default.hand.actuators, 2] == pytest.approx(-0.1))
    assert np.all(default.model.actuator_ctrllimited[default.hand.actuators])
    dofs = bench.hand.joint_dof
    assert np.allclose(bench.model.dof_damping[dofs], 0.05) and np.allclose(bench.model.dof_armature[dofs], 2e-4)
    assert np.allclose(bench.model.dof_frictionloss[dofs], 0.01)
    arm = {"robot0:hand mount", "robot0:forearm", "robot0:wrist"}
    owners = {s.model.body(int(s.model.geom_bodyid[g])).name for s in (bench, default) for g in s.hand_geoms}
    assert arm & {bench.model.body(int(bench.model.geom_bodyid[g])).name for g in bench.hand_geoms} == set()
    assert arm - owners != arm  # the default scene still collides with the forearm / wrist
    assert (bench.config.tracked_point, default.config.tracked_point) == ("origin", "com")
    assert bench.config.reject_self_penetration and not default.config.reject_self_penetration


def test_object_mass_from_density(shadow):
    scene = build_scene(shadow, BOX, "default")
    assert scene.object_mass == pytest.approx(scene.config.object_density * 0.06 ** 3, rel=1e-6)


def test_shadow_wrist_is_welded_through_the_palm(shadow):
    scene = build_scene(shadow, BOX)
    wrist = [shadow.joint_names.index(n) for n in ("robot0:WRJ1", "robot0:WRJ0")]
    assert scene.rule.arm_joints.tolist() == wrist and scene.palm_mocap >= 0
    model = scene.model
    assert model.body(int(model.eq_obj2id[model.equality("palm_weld").id])).name == "robot0:palm"
    assert not model.eq_active0[scene.object_hold]


def test_scene_pickles_for_worker_processes(shadow):
    scene = build_scene(shadow, BOX)
    copy = pickle.loads(pickle.dumps(scene))
    assert copy.model.nq == scene.model.nq and copy.joint_names == scene.joint_names
    assert np.array_equal(copy.hand.actuators, scene.hand.actuators)


def test_default_rule_is_relative_to_the_open_pose(shadow):
    rule = closing_rule(shadow)
    q = 0.5 * shadow.joint_limits.double().numpy()[:, 1]  # inside the limits, open pose is 0
    pre, squeeze = rule.targets(q, 0.9), rule.targets(q, 1.1)
    fingers = np.setdiff1d(np.arange(shadow.dof), rule.arm_joints)
    assert np.allclose(pre[fingers], 0.9 * q[fingers]) and np.allclose(squeeze[fingers], 1.1 * q[fingers])
    assert np.array_equal(pre[rule.arm_joints], q[rule.arm_joints])
    assert np.array_equal(squeeze[rule.arm_joints], q[rule.arm_joints])
    beyond = rule.targets(shadow.joint_limits.double().numpy()[:, 1], 1.1)  # squeeze may pass a limit
    assert beyond[fingers].max() > shadow.joint_limits[:, 1].max()


@pytest.mark.skipif(missing_hand_reason("panda") is not None, reason=str(missing_hand_reason("panda")))
def test_rule_opens_a_gripper_whose_open_pose_is_not_zero():
    panda = get_hand("panda")
    rule = closing_rule(panda)
    q = np.array([0.02, 0.02])  # open pose is 0.04 m per finger; closing goes toward 0
    assert rule.targets(q, 0.9) == pytest.approx([0.022, 0.022])
    assert rule.targets(q, 1.1) == pytest.approx([0.018, 0.018])
    assert rule.arm_joints.size == 0


def test_bad_grasp_arrays_are_refused(shadow):
    from equigrasp.sim import ShakeTest

    judge = ShakeTest(build_scene(shadow, BOX))
    with pytest.raises(InvalidInputError, match=r"\(24,\)"):
        judge(np.eye(4), np.zeros(22))
    with pytest.raises(InvalidInputError, match="finite"):
        judge(np.full((4, 4), np.nan), np.zeros(24))


def test_mujoco_volume_weighs_slivers_that_a_unit_density_cannot():
    """CoACD makes parts of a few mm^3 (shapes/357 has 43, 21 of them below MuJoCo's inertia
    floor at 1 kg/m^3); their volume must still come back, exactly as the hull's."""
    import trimesh

    from equigrasp.sim.scene import mujoco_volume

    sliver = trimesh.creation.box(extents=(0.005, 0.0006, 0.002))
    assert mujoco_volume(sliver) == pytest.approx(sliver.volume, rel=1e-6)
    big = trimesh.creation.box(extents=(0.1, 0.05, 0.02))
    assert mujoco_volume(big) == pytest.approx(big.volume, rel=1e-9)

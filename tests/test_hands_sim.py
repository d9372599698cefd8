"""MuJoCo simulation models: actuators, the mocap weld, Panda's mirrored fingers, objects."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from equigrasp.hands import get_hand, hand_names
from equigrasp.hands.sim import add_object_body, simulation_model

ACTUATORS = {"shadow": 24, "allegro": 16, "leap": 16, "panda": 1}


def _pose(angle: float, position) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = position
    return T


@pytest.mark.parametrize("name", hand_names())
def test_hand_holds_its_pose_and_tracks_joint_targets(name):
    hand = get_hand(name)
    spec = hand.mujoco_spec()
    spec.option.gravity = [0, 0, 0]
    sim = simulation_model(hand, spec)
    assert sim.model.nu == ACTUATORS[name] == len(sim.actuator_joints)
    data = mujoco.MjData(sim.model)
    lo, hi = hand.joint_limits[:, 0].numpy(), hand.joint_limits[:, 1].numpy()
    start = np.clip(hand.canonical_open_pose().numpy(), lo, hi)
    target = lo + 0.4 * (hi - lo)
    pose = _pose(0.3, [0.1, -0.2, 0.3])
    sim.set_state(data, pose, start)
    data.ctrl[sim.actuators] = sim.ctrl_from_joints(target)
    for _ in range(1500):
        mujoco.mj_step(sim.model, data)
    root = sim.link_bodies[0]
    assert np.abs(data.xpos[root] - pose[:3, 3]).max() < 2e-3
    assert np.abs(data.xmat[root].reshape(3, 3) - pose[:3, :3]).max() < 2e-2
    reached = np.abs(data.qpos[sim.joint_qpos] - target) / (hi - lo)
    assert np.median(reached) < 0.05


def test_moving_the_mocap_body_moves_the_hand():
    hand = get_hand("shadow")
    spec = hand.mujoco_spec()
    spec.option.gravity = [0, 0, 0]
    sim = simulation_model(hand, spec)
    data = mujoco.MjData(sim.model)
    sim.set_state(data, np.eye(4), hand.canonical_open_pose().numpy())
    data.mocap_pos[sim.mocap] = [0.05, 0.0, 0.0]
    for _ in range(1000):
        mujoco.mj_step(sim.model, data)
    assert np.abs(data.xpos[sim.link_bodies[0]] - [0.05, 0, 0]).max() < 2e-3


def test_panda_fingers_mirror_each_other_under_one_actuator():
    hand = get_hand("panda")
    sim = hand.mujoco_model()
    assert sim.actuator_joints == ((0, 1),)
    assert sim.ctrl_from_joints(np.array([0.01, 0.03])).tolist() == pytest.approx([0.02])
    data = mujoco.MjData(sim.model)
    sim.set_state(data, np.eye(4), np.array([0.01, 0.03]))
    for _ in range(1000):
        mujoco.mj_step(sim.model, data)
    q = data.qpos[sim.joint_qpos]
    assert abs(q[0] - q[1]) < 1e-3 and abs(q.mean() - 0.02) < 2e-3


def test_an_object_body_can_be_added_and_placed():
    hand = get_hand("shadow")
    spec = hand.mujoco_spec()
    body = add_object_body(spec)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0, 0], density=1000)
    sim = simulation_model(hand, spec)
    model = sim.model
    data = mujoco.MjData(model)
    address = model.joint("object_free").qposadr[0]
    data.qpos[address:address + 7] = [0.1, 0.2, 0.3, 1, 0, 0, 0]
    mujoco.mj_kinematics(model, data)
    assert np.allclose(data.xpos[model.body("object").id], [0.1, 0.2, 0.3])
    assert model.nq == 7 + hand.dof + 7

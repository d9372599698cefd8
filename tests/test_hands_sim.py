"""MuJoCo simulation models: actuators, the mocap weld, Panda's mirrored fingers, objects."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
import trimesh
from test_hands_kinematics import random_grasps

from equigrasp.geometry.primitives import primitive_sdf
from equigrasp.hands import get_hand, hand_names
from equigrasp.hands.collision import GEOM_TYPE, primitive_mesh
from equigrasp.hands.sim import add_object_body, simulation_model
from extras import needs_hand

ACTUATORS = {"shadow": 24, "allegro": 16, "leap": 16, "panda": 1}


def _pose(angle: float, position) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = position
    return T


@pytest.mark.parametrize("name", hand_names())
def test_hand_holds_its_pose(name):
    hand = get_hand(name)
    spec = hand.mujoco_spec()
    spec.option.gravity = [0, 0, 0]
    sim = simulation_model(hand, spec)
    assert sim.model.nu == ACTUATORS[name] == len(sim.actuator_joints)
    data = mujoco.MjData(sim.model)
    lo, hi = hand.joint_limits[:, 0].numpy(), hand.joint_limits[:, 1].numpy()
    pose = _pose(0.3, [0.1, -0.2, 0.3])
    sim.set_state(data, pose, hand.canonical_open_pose().numpy())
    data.ctrl[sim.actuators] = sim.ctrl_from_joints(lo + 0.4 * (hi - lo))
    for _ in range(1500):
        mujoco.mj_step(sim.model, data)
    root = sim.link_bodies[0]
    assert np.abs(data.xpos[root] - pose[:3, 3]).max() < 2e-3
    assert np.abs(data.xmat[root].reshape(3, 3) - pose[:3, :3]).max() < 2e-2


def _self_clearance(hand, joints: torch.Tensor, spacing: float = 3e-3) -> torch.Tensor:
    """(B,) smallest distance (m) between the primitives of any self-collision pair, from the
    HandModel SDF of each link at points sampled on the other link's primitives."""
    parts, owner = [], []
    for k, p in enumerate(hand.primitives):
        mesh = primitive_mesh(p.kind, p.size)
        local, _ = trimesh.sample.sample_surface(mesh, int(mesh.area / spacing**2) + 50, seed=k)
        parts.append(torch.tensor(np.asarray(local)))
        owner += [p.link] * len(local)
    b = joints.shape[0]
    pose = hand.pose(torch.eye(3, dtype=joints.dtype).expand(b, 3, 3), joints.new_zeros(b, 3), joints)
    T = pose.primitive_poses()
    points = torch.cat([x @ T[:, k, :3, :3].transpose(1, 2) + T[:, k, None, :3, 3] for k, x in enumerate(parts)], 1)
    per_link, owner = pose.link_signed_distance(points), torch.tensor(owner)
    out = torch.full((b,), float("inf"), dtype=joints.dtype)
    for i, j in hand.self_collision_link_index.tolist():
        out = torch.minimum(out, per_link[:, i][:, owner == j].amin(1))
        out = torch.minimum(out, per_link[:, j][:, owner == i].amin(1))
    return out


@pytest.mark.parametrize("name", hand_names())
def test_joints_reach_their_targets_unless_the_energy_sees_self_collision(name):
    """One source of truth for self-collision: MuJoCo collides only self_collision_pairs, and
    every joint reaches its target (gravity off) wherever the HandModel SDF says those pairs stay
    apart. Targets: a fraction f of the way from the open pose to each joint's upper / lower limit."""
    hand = get_hand(name)
    spec = hand.mujoco_spec()
    spec.option.gravity = [0, 0, 0]
    sim = simulation_model(hand, spec)
    model = sim.model
    pairs = {frozenset(p) for p in hand.self_collision_pairs}
    q0 = hand.canonical_open_pose().double()
    # Shadow's model file keeps its joints 0.01 rad (jnt_margin) off their limits
    tolerance = 1e-3 + model.jnt_margin[[model.joint(n).id for n in hand.joint_names]]
    checked = 0
    for f in (0.15, 0.3, 0.45):
        for limit in hand.joint_limits.double().T:
            target = q0 + f * (limit - q0)
            path = q0 + torch.linspace(0, 1, 4, dtype=torch.float64)[:, None] * (target - q0)
            free = float(_self_clearance(hand, path).min()) > 5e-4
            data = mujoco.MjData(model)
            sim.set_state(data, np.eye(4), q0.numpy())
            data.ctrl[sim.actuators] = sim.ctrl_from_joints(target.numpy())
            for step in range(1500):
                mujoco.mj_step(model, data)
                for c in data.contact[:data.ncon] if step % 10 == 0 else ():
                    bodies = (model.body(model.geom_bodyid[c.geom1]).name, model.body(model.geom_bodyid[c.geom2]).name)
                    assert frozenset(bodies) in pairs, f"MuJoCo collides {bodies}, not a self-collision pair"
            if free:
                error = np.abs(data.qpos[sim.joint_qpos] - target.numpy())
                worst = int(np.argmax(error - tolerance))
                assert error[worst] <= tolerance[worst], (
                    f"f={f}: {hand.joint_names[worst]} at {data.qpos[sim.joint_qpos][worst]:.4f}, "
                    f"target {float(target[worst]):.4f}")
                checked += 1
    assert checked >= 3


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


@needs_hand("panda")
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


@pytest.mark.parametrize("name", hand_names())
def test_simulation_collides_with_exactly_the_hand_primitives(name):
    """MuJoCo's hand collision geoms are HandModel.primitives (kind, size, link, pose) and its
    geom distance equals the per-primitive SDF, so the judge collides what the energy sees."""
    hand = get_hand(name)
    spec = hand.mujoco_spec()
    probe = spec.worldbody.add_body(name="probe", mocap=True)
    probe.add_geom(name="probe", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[1e-4, 0, 0], contype=0, conaffinity=0)
    sim = simulation_model(hand, spec)
    model, data = sim.model, mujoco.MjData(sim.model)
    hand_geoms = {g for g in range(model.ngeom) if model.geom_bodyid[g] in set(sim.link_bodies)}
    colliding = {g for g in hand_geoms if model.geom_contype[g] or model.geom_conaffinity[g]}
    assert colliding == set(sim.collision_geoms.tolist()) and len(colliding) == len(hand.primitives)
    assert all(model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH for g in hand_geoms - colliding)
    assert np.allclose(model.body_mass[sim.link_bodies], hand.mj_model.body_mass[[
        hand.mj_model.body(n).id for n in hand.link_names]])
    for k, p in enumerate(hand.primitives):
        g = sim.collision_geoms[k]
        assert model.geom_type[g] == GEOM_TYPE[p.kind] and np.allclose(model.geom_size[g], p.size, atol=1e-12)
        assert model.geom_bodyid[g] == sim.link_bodies[p.link]
        assert model.geom_margin[g] == 0.0 and model.geom_gap[g] == 0.0
    rotation, translation, joints = random_grasps(hand, 4, seed=20)
    T = hand.pose(rotation, translation, joints).primitive_poses().numpy()
    rng = np.random.default_rng(0)
    worst_pose = worst_distance = 0.0
    for b in range(4):
        T_world_root = np.eye(4)
        T_world_root[:3, :3], T_world_root[:3, 3] = rotation[b].numpy(), translation[b].numpy()
        sim.set_state(data, T_world_root, joints[b].numpy())
        mujoco.mj_kinematics(model, data)
        for k, p in enumerate(hand.primitives):
            g = sim.collision_geoms[k]
            R, t = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]
            worst_pose = max(worst_pose, np.abs(R - T[b, k, :3, :3]).max(), np.abs(t - T[b, k, :3, 3]).max())
            local = rng.uniform(-1, 1, (10, 3)) * (np.abs(p.size).max() + p.size[:3] + 0.01)
            ours = primitive_sdf(p.kind, torch.tensor(p.size), torch.tensor(local))
            for x, d in zip(local @ T[b, k, :3, :3].T + T[b, k, :3, 3], ours.tolist()):
                data.geom_xpos[model.geom("probe").id] = x
                theirs = mujoco.mj_geomDistance(model, data, g, model.geom("probe").id, 1.0, None) + 1e-4
                worst_distance = max(worst_distance, abs(theirs - d))
    assert worst_pose < 1e-5 and worst_distance < 1e-5

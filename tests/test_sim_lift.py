"""The gravity-on lift-and-shake test: Panda pad geometry, a held thin box against a missed one,
the static friction limit of the grip, the judge's mass convention, backends and errors."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from extras import missing_hand_reason

from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand
from equigrasp.hands.parallel_jaw import pad_geometry
from equigrasp.objects import load_object
from equigrasp.sim import build_scene
from equigrasp.sim.lift import (
    LiftConfig,
    LiftResult,
    build_lift_scene,
    lift_and_shake,
    placements,
)

pytestmark = pytest.mark.skipif(missing_hand_reason("panda") is not None, reason=str(missing_hand_reason("panda")))

BOX = "primitives/box_x100_y060_z025"  # 100 x 60 x 25 mm, grasped across its 25 mm side (z)
FRICTION = 0.6  # the default preset's sliding friction


@pytest.fixture(scope="module")
def hand():
    return get_hand("panda")


@pytest.fixture(scope="module")
def pads(hand):
    return pad_geometry(hand)


def box_grasps(hand, pads, pad_centres_x) -> Grasp:
    """Grasps across the box's z side, approaching along -x, the pad centre at (x, 0, 0)."""
    images = np.stack([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], axis=1)  # closing, approach, binormal
    R = images @ pads.basis.T
    t = np.stack([np.array([x, 0.0, 0.0]) - R @ pads.centre for x in pad_centres_x])
    b = len(pad_centres_x)
    q = np.tile(pads.joints_for_gap(0.025), (b, 1))
    return Grasp("panda", torch.tensor(np.tile(R, (b, 1, 1))).float(), torch.tensor(t).float(), torch.tensor(q).float(),
                 hand.joint_names, pregrasp_joints=torch.tensor(np.tile(pads.open_joints, (b, 1))).float(),
                 object_id=BOX)


def test_pad_geometry_matches_the_joint_limits_and_the_collision_boxes(hand, pads):
    upper, lower = hand.joint_limits[:, 1].double().numpy(), hand.joint_limits[:, 0].double().numpy()
    assert pads.open_gap == pytest.approx(upper.sum(), abs=1e-6)  # 2 x 0.04 m
    assert pads.closed_gap == pytest.approx(lower.sum(), abs=1e-6)
    assert np.linalg.det(pads.basis) == pytest.approx(1.0, abs=1e-9)
    q = hand.canonical_open_pose().double()[None]
    eye, zero = torch.eye(3, dtype=torch.float64)[None], torch.zeros(1, 3, dtype=torch.float64)
    tips = hand.fingertip_frames(eye, zero, q)[0, :, :3, 3].numpy()
    assert np.linalg.norm(pads.centre - tips.mean(axis=0)) < 1e-3  # the spec's pad centres, to 1 mm
    for gap in (0.0, 0.013, 0.08):
        assert pads.gap_for_joints(pads.joints_for_gap(gap)) == pytest.approx(gap, abs=1e-12)
    # brute force: points 0.2 mm behind the first pad face, on a 0.25 mm grid; the inside ones span the pad
    s = np.linspace(-0.015, 0.015, 121)
    A, B = np.meshgrid(s, s, indexing="ij")
    plane = (pads.centre - (pads.open_gap / 2 + 2e-4) * pads.closing_axis
             + A.reshape(-1, 1) * pads.approach + B.reshape(-1, 1) * pads.binormal)
    inside = hand.signed_distance(torch.from_numpy(plane)[None], eye, zero, q)[0].numpy() < 0
    along_a, along_b = A.reshape(-1)[inside], B.reshape(-1)[inside]
    assert along_a.min() == pytest.approx(-pads.half_length, abs=3e-4)
    assert along_a.max() == pytest.approx(pads.half_length, abs=3e-4)
    assert along_b.max() == pytest.approx(pads.half_width, abs=3e-4)


def test_thin_box_is_held_and_the_grasp_5_cm_off_it_drops(hand, pads):
    config = LiftConfig()
    held, missed = lift_and_shake(box_grasps(hand, pads, [0.03, 0.08]), BOX, config, workers=1)
    assert held.success and held.reason == "passed" and held.phase == "done"
    assert held.displacement < config.max_displacement and held.penetration == 0.0
    total = (config.settle_time + config.lift_time + 2 * config.shake_time + config.hold_time)
    assert held.time_held == pytest.approx(total, abs=1e-9)
    assert held.grip_width == pytest.approx(0.025, abs=5e-4)  # the pads closed onto the 25 mm side
    assert not missed.success and missed.reason == "dropped" and missed.phase == "settle"
    assert missed.grip_width < 0.001 and missed.time_held < 0.2  # fingers shut on nothing; it fell


def test_grip_holds_the_weight_exactly_from_the_friction_limit(hand, pads):
    """Two pads at friction mu hold m g once each presses with m g / (2 mu): gravity, the judge's
    mass and the pad force are all in play."""
    obj = load_object(BOX)
    mass = 400.0 * obj.volume  # the default preset's density
    critical = mass * 9.81 / (2 * FRICTION)
    still = LiftConfig(lift_height=0.0, shake_cycles=0, settle_time=0.8, hold_time=0.0)
    grasp = box_grasps(hand, pads, [0.03])
    weak, firm = (lift_and_shake(grasp, obj, still.replace(grip_force=f * critical), workers=1)[0] for f in (0.8, 1.25))
    assert not weak.success and weak.phase == "settle"
    assert firm.success and firm.displacement < 1e-3


def test_object_mass_follows_the_judge(hand):
    obj = load_object(BOX)
    lift = build_lift_scene(hand, obj)
    assert lift.scene.object_mass == pytest.approx(build_scene(hand, obj, "default").object_mass, rel=1e-9)
    assert lift.scene.object_mass == pytest.approx(400.0 * obj.volume, rel=1e-4)
    assert tuple(lift.scene.model.opt.gravity) == (0.0, 0.0, -9.81)


def test_process_pool_and_explicit_placement_give_the_serial_results(hand, pads):
    grasps = box_grasps(hand, pads, [0.03, 0.04, 0.055, 0.08])
    serial = lift_and_shake(grasps, BOX, workers=1)
    assert lift_and_shake(grasps, BOX, workers=2) == serial
    T = np.tile(np.eye(4), (4, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = grasps.rotation.double().numpy(), grasps.translation.double().numpy()
    placed = placements(T, LiftConfig(), pads)
    assert lift_and_shake(grasps, BOX, workers=1, T_world_object=placed) == serial
    world_root = placed @ T  # top down: approach along world -z, closing axis along +x
    assert np.allclose(world_root[:, :3, :3] @ pads.approach, [0, 0, -1], atol=1e-6)
    assert np.allclose(world_root[:, :3, :3] @ pads.closing_axis, [1, 0, 0], atol=1e-6)


def test_other_orientations_run_and_random_ones_need_a_generator(hand, pads):
    grasps = box_grasps(hand, pads, [0.03])
    assert isinstance(lift_and_shake(grasps, BOX, LiftConfig(orientation="object"), workers=1)[0], LiftResult)
    config = LiftConfig(orientation="random")
    with pytest.raises(InvalidInputError, match="generator"):
        lift_and_shake(grasps, BOX, config, workers=1)
    a = lift_and_shake(grasps, BOX, config, workers=1, generator=torch.Generator().manual_seed(0))
    b = lift_and_shake(grasps, BOX, config, workers=1, generator=torch.Generator().manual_seed(0))
    assert a == b


def test_penetrating_grasp_is_rejected_unsimulated(hand, pads):
    deep = lift_and_shake(box_grasps(hand, pads, [-0.02]), BOX, workers=1)[0]  # palm inside the box
    assert not deep.success and deep.reason == "penetration" and deep.phase == "placement"
    assert deep.penetration > LiftConfig().max_penetration and math.isnan(deep.displacement)


def test_non_parallel_jaw_hands_and_bad_settings_are_refused(pads):
    with pytest.raises(InvalidInputError, match="parallel-jaw"):
        pad_geometry(SimpleNamespace(name="shadow"))  # the check reads the name only
    bad = [{"orientation": "sideways"}, {"grip_force": 0.0}, {"shake_cycles": -1}, {"shake_cycles": 1.5},
           {"scene": "nope"}, {"max_displacement": 0.0}, {"lift_height": -0.1}, {"check_interval": float("nan")}]
    for change in bad:
        with pytest.raises(InvalidInputError, match="LiftConfig"):
            LiftConfig(**change)

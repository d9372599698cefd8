"""Antipodal sampling for the Panda hand: friction cones, widths, finger placement, open-pose
clearance against a dense brute-force reference, determinism, errors, and the labelled shard."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from extras import missing_hand_reason

from equigrasp.data.shards import read_shard, write_shard
from equigrasp.data.synthesis import antipodal as ap
from equigrasp.data.synthesis.antipodal import (
    AntipodalConfig,
    antipodal_candidates,
    panda_shard,
)
from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand
from equigrasp.hands.parallel_jaw import pad_geometry
from equigrasp.objects import load_object

pytestmark = pytest.mark.skipif(missing_hand_reason("panda") is not None, reason=str(missing_hand_reason("panda")))

OBJECTS = ("primitives/box_x100_y060_z025", "primitives/cylinder_r030_h120")
# ray_spread > 0 so that the cone test at p1 is not trivially passed
CONFIG = AntipodalConfig(num_candidates=24, ray_spread=0.8, approach_samples=3)


@pytest.fixture(scope="module")
def hand():
    return get_hand("panda")


@pytest.fixture(scope="module", params=OBJECTS)
def sampled(request, hand):
    obj = load_object(request.param)
    grasps, info = antipodal_candidates(hand, obj, CONFIG, generator=torch.Generator().manual_seed(0))
    return obj, grasps, info


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True)


def _angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.arccos((_unit(a) * _unit(b)).sum(-1).clamp(-1.0, 1.0))


def test_returns_the_requested_number_with_contacts(sampled, hand):
    obj, grasps, info = sampled
    assert len(grasps) == CONFIG.num_candidates and grasps.object_id == obj.name and grasps.hand == "panda"
    assert grasps.contacts.shape == (len(grasps), 2, 3) and grasps.normals.shape == (len(grasps), 2, 3)
    grasps.validate(hand.joint_limits)
    assert info["reason"] == "" and info["collision_free"] >= len(grasps)


def test_pairs_lie_in_both_friction_cones_and_fit_the_gripper(sampled):
    obj, grasps, info = sampled
    p1, p2 = grasps.contacts[:, 0].double(), grasps.contacts[:, 1].double()
    n1, n2 = grasps.normals[:, 0].double(), grasps.normals[:, 1].double()
    limit = math.atan(CONFIG.friction)
    cone1, cone2 = _angle(p2 - p1, -n1), _angle(p1 - p2, -n2)
    assert float(torch.maximum(cone1, cone2).max()) < limit + 1e-5
    assert float(cone1.max()) > 0.05  # the spread rays really leave the normal
    width = (p2 - p1).norm(dim=-1)
    assert torch.allclose(width, info["width"].double(), atol=1e-6)
    assert float(width.min()) >= CONFIG.min_width
    assert float((width + CONFIG.width_margin).max()) <= 2 * 0.04 + 1e-6  # Panda opens 2 x 0.04 m
    # contacts on the surface, normals outward unit normals there
    assert float(obj.signed_distance(grasps.contacts.double()).abs().max()) < 1e-6
    assert torch.allclose(grasps.normals.norm(dim=-1), torch.ones(len(grasps), 2), atol=1e-6)
    _, closest_normal = obj.closest_points(grasps.contacts.double())
    assert float((closest_normal * grasps.normals.double()).sum(-1).min()) > 1 - 1e-6


def test_closing_axis_is_the_pair_axis_and_the_pads_hold_the_midpoint(sampled, hand):
    _, grasps, info = sampled
    g = grasps.to(torch.float64)
    axis = _unit(g.contacts[:, 1] - g.contacts[:, 0])
    tips = hand.fingertip_frames(g.rotation, g.translation, g.joints)[:, :, :3, 3]  # pads at the contact width
    closing = _unit(tips[:, 1] - tips[:, 0])
    assert float(torch.linalg.cross(closing, axis).norm(dim=-1).max()) < 1e-6
    assert float((closing * axis).sum(-1).min()) > 0  # first finger on p1
    # at the grasp joints the pad faces (fingertip frames lie on them) pass through p1 and p2
    assert float(((tips[:, 0] - g.contacts[:, 0]) * axis).sum(-1).abs().max()) < 1e-6
    assert float(((tips[:, 1] - g.contacts[:, 1]) * axis).sum(-1).abs().max()) < 1e-6
    # the midpoint lies between the pads: on the centre plane, within the pads' common extent
    pads = pad_geometry(hand)
    midpoint = 0.5 * (g.contacts[:, 0] + g.contacts[:, 1])
    local = ((midpoint - g.translation)[:, None, :] @ g.rotation)[:, 0].numpy() - pads.centre
    assert np.abs(local @ pads.closing_axis).max() < 1e-6
    assert np.abs(local @ pads.binormal).max() < 1e-6
    depth = -(local @ pads.approach)  # toward the palm
    assert np.allclose(depth, info["depth"].numpy(), atol=1e-6)
    lo, hi = CONFIG.depth_range
    assert depth.min() >= lo - 1e-6 and depth.max() <= hi + 1e-6 and hi <= pads.half_length
    # open fingers leave the contacts and the midpoint clear
    q_open = g.pregrasp_joints
    clear = hand.signed_distance(torch.stack([g.contacts[:, 0], g.contacts[:, 1], midpoint], 1),
                                 g.rotation, g.translation, q_open)
    assert float(clear.min()) > 0.0


def test_open_pose_penetration_is_below_the_threshold_by_a_dense_reference(sampled, hand):
    obj, grasps, info = sampled
    assert float(info["penetration"].max()) <= CONFIG.max_penetration
    g = grasps.to(torch.float64)
    dense = CONFIG.replace(object_points=20000, edge_spacing=0.0005)
    object_points = ap._object_points(obj, dense, torch.Generator().manual_seed(7))
    inside_hand = hand.signed_distance(object_points.expand(len(g), -1, -1).contiguous(), g.rotation,
                                       g.translation, g.pregrasp_joints, max_distance=0.0)
    hand_points = ap._hand_points(hand, 0.001) @ g.rotation.transpose(1, 2) + g.translation[:, None]
    lo, hi = (torch.from_numpy(b) for b in obj.bounds)
    inside_object = obj.signed_distance(hand_points[((hand_points >= lo) & (hand_points <= hi)).all(-1)])
    deepest = max(float(-inside_hand.min()), float(-inside_object.min()) if inside_object.numel() else 0.0)
    assert deepest <= CONFIG.max_penetration + 2.5e-4  # sampled estimate vs 20 k points / 1 mm spacing


def test_same_seed_same_grasps_other_seed_others(hand):
    obj = load_object(OBJECTS[0])
    config = CONFIG.replace(num_candidates=8)
    a, info_a = antipodal_candidates(hand, obj, config, generator=torch.Generator().manual_seed(3))
    b, info_b = antipodal_candidates(hand, obj, config, generator=torch.Generator().manual_seed(3))
    c, _ = antipodal_candidates(hand, obj, config, generator=torch.Generator().manual_seed(4))
    for name in ("rotation", "translation", "joints", "contacts", "normals"):
        assert torch.equal(getattr(a, name), getattr(b, name))
    assert torch.equal(info_a["penetration"], info_b["penetration"])
    assert not torch.equal(a.translation, c.translation)


def test_object_too_large_everywhere_gives_an_empty_result_and_a_shard_error(hand):
    big = "primitives/box_x080_y080_z080"  # every antipodal pair is 80 mm wide
    grasps, info = antipodal_candidates(hand, load_object(big), CONFIG.replace(max_pairs=64),
                                        generator=torch.Generator().manual_seed(0))
    assert len(grasps) == 0 and grasps.contacts.shape == (0, 2, 3)
    assert "too large" in info["reason"] and info["antipodal"] > 0 and info["fitting"] == 0
    with pytest.raises(InvalidInputError, match="too large"):
        panda_shard(big, CONFIG.replace(max_pairs=64))


def test_non_panda_hand_and_bad_settings_are_refused(hand):
    obj = load_object(OBJECTS[0])
    gen = torch.Generator().manual_seed(0)
    shadow = SimpleNamespace(name="shadow")  # the check reads the name only; building Shadow takes 7 s
    with pytest.raises(InvalidInputError, match="parallel-jaw"):
        antipodal_candidates(shadow, obj, CONFIG, generator=gen)
    with pytest.raises(InvalidInputError, match="generator"):
        antipodal_candidates(hand, obj, CONFIG, generator=None)
    with pytest.raises(InvalidInputError, match="leaves the pads"):
        antipodal_candidates(hand, obj, CONFIG.replace(depth_range=(0.0, 0.02)), generator=gen)
    bad = [{"friction": 0.0}, {"num_candidates": 0}, {"approach_samples": 1.5}, {"depth_range": (0.003, -0.003)},
           {"ray_spread": 1.5}, {"width_margin": -0.001}, {"max_penetration": float("nan")},
           {"hand_spacing": 0.0}]
    for change in bad:
        with pytest.raises(InvalidInputError, match="AntipodalConfig"):
            AntipodalConfig(**change)


def test_panda_shard_labels_positives_and_negatives(tmp_path):
    shard = panda_shard(OBJECTS[0], CONFIG.replace(num_candidates=6), seed=1, workers=1)
    b = len(shard.grasp)
    assert b == 6 and shard.grasp.object_id == OBJECTS[0]
    assert all(r in ("passed", "penetration", "slipped", "dropped") for r in shard.reason)
    assert np.array_equal(shard.success, np.array([r == "passed" for r in shard.reason]))
    for name in ("width", "cone_angle", "penetration", "lift_displacement", "judge_default"):
        assert shard.metrics[name].shape == (b,)
    for name in ("shake_displacement", "shake_passed", "shake_rotation"):
        assert shard.metrics[name].shape == (b, 6)
    assert set(np.unique(shard.metrics["judge_default"])) <= {0.0, 1.0}
    assert np.array_equal(shard.metrics["judge_default"] == 1, shard.metrics["shake_passed"].all(axis=1))
    assert float(shard.metrics["cone_angle"].max()) < math.atan(CONFIG.friction) + 1e-6
    attrs = json.loads(json.dumps(shard.attrs))
    assert attrs["seed"] == 1 and attrs["antipodal_config"]["num_candidates"] == 6 and attrs["seconds"] > 0
    back = read_shard(write_shard(tmp_path / "s.h5", shard))
    assert np.array_equal(back.success, shard.success) and back.reason == shard.reason

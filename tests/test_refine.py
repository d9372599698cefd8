"""Refinement: the cloud as an object, the synthesiser started from given grasps, the wrapper."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from equigrasp.data.synthesis.config import SynthesisConfig
from equigrasp.data.synthesis.energy import SynthesisProblem
from equigrasp.data.synthesis.init import initial_poses
from equigrasp.data.synthesis.optimise import (
    encode,
    evaluate,
    initial_state,
    nearest_contacts,
    synthesise,
)
from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand
from equigrasp.methods.base import OracleGenerator
from equigrasp.methods.refine import Refined, refine
from equigrasp.objects import load_object
from equigrasp.objects.cloud import CloudObject

SPHERE = "primitives/sphere_r040"
CONFIG = SynthesisConfig(batch_size=6, iterations=30, num_object_points=256, self_penetration="keypoint",
                         starting_temperature=1.0, step_size_period=10, annealing_period=10)


pytestmark = pytest.mark.usefixtures("one_thread")


def sphere_cloud(n=4000, radius=0.04, seed=0):
    g = torch.Generator().manual_seed(seed)
    normals = torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=torch.float64), dim=1)
    return torch.cat([radius * normals, normals], dim=1)


def start_grasps(hand, n=6, seed=0):
    rotation, translation, joints = initial_poses(hand, load_object(SPHERE), CONFIG, torch.Generator().manual_seed(seed),
                                                  batch_size=n)
    return Grasp(hand.name, rotation.float(), translation.float(), joints.float(), tuple(hand.joint_names),
                 object_id=SPHERE)


def test_cloud_object_distances_match_the_sphere():
    obj = CloudObject(sphere_cloud())
    directions = torch.nn.functional.normalize(torch.randn(50, 3, generator=torch.Generator().manual_seed(1),
                                                           dtype=torch.float64), dim=1)
    for radius in (0.06, 0.03):
        points = (radius * directions).requires_grad_(True)
        distance = obj.signed_distance(points)
        torch.testing.assert_close(distance, torch.full((50,), radius - 0.04, dtype=torch.float64), atol=2e-4, rtol=0)
        (grad,) = torch.autograd.grad(distance.sum(), points)
        assert float((grad * directions).sum(1).min()) > 0.99  # the gradient is the outward normal
        closest, normal = obj.closest_points(points.detach())
        torch.testing.assert_close(closest.norm(dim=1), torch.full((50,), 0.04, dtype=torch.float64), atol=2e-4, rtol=0)
        assert float((normal * directions).sum(1).min()) > 0.99
    assert obj.centroid.shape == (3,) and abs(obj.centroid).max() < 2e-3
    points, normals = obj.sample_surface(10, generator=torch.Generator().manual_seed(0))
    assert points.shape == normals.shape == (10, 3)
    assert obj.sample_surface(5000, generator=torch.Generator().manual_seed(0))[0].shape == (5000, 3)


@pytest.mark.parametrize("bad,match", [
    (sphere_cloud()[:, :3], r"\(N, 6\)"),
    (sphere_cloud()[:8], "at least 16"),
    (torch.cat([sphere_cloud()[:, :3], 2 * sphere_cloud()[:, 3:]], 1), "unit vectors"),
    (torch.full((20, 6), math.nan), "NaN"),
])
def test_cloud_object_refuses_bad_clouds(bad, match):
    with pytest.raises(InvalidInputError, match=match):
        CloudObject(bad)


def test_a_started_run_begins_at_the_given_grasps_with_their_nearest_contacts():
    hand = get_hand("shadow")
    obj = load_object(SPHERE)
    start = start_grasps(hand)
    config = dataclasses.replace(CONFIG, iterations=1)
    problem = SynthesisProblem.build(hand, obj, config, torch.Generator().manual_seed(0))
    result = synthesise(hand, obj, config, generator=torch.Generator().manual_seed(0), problem=problem, start=start)
    index = nearest_contacts(problem, start.rotation.double(), start.translation.double(), start.joints.double())
    _, energy, _ = evaluate(problem, encode(start.rotation, start.translation, start.joints, config), index)
    torch.testing.assert_close(result.history["total"][0], energy.mean(), rtol=1e-5, atol=1e-6)
    candidates, _ = hand.pose(start.rotation, start.translation, start.joints).contact_candidates()
    gaps = obj.signed_distance(candidates.double()).abs()
    chosen = gaps.gather(1, index)
    assert bool((chosen.max(1).values <= gaps.sort(1).values[:, config.num_contacts - 1] + 1e-12).all())
    with pytest.raises(InvalidInputError, match="start must be a Grasp of 6"):
        synthesise(hand, obj, config, generator=torch.Generator(), start=start[:3])
    with pytest.raises(InvalidInputError, match="start must be a Grasp"):
        synthesise(get_hand("allegro"), obj, config, generator=torch.Generator(), start=start)


def test_refine_lowers_the_energy_against_the_cloud_and_is_deterministic():
    hand = get_hand("shadow")
    start = start_grasps(hand)
    cloud = sphere_cloud(2048).float()
    obj = CloudObject(cloud)
    config = dataclasses.replace(CONFIG, batch_size=len(start))
    problem = SynthesisProblem.build(hand, obj, config, torch.Generator().manual_seed(0))
    before = synthesise(hand, obj, dataclasses.replace(config, iterations=1), generator=torch.Generator().manual_seed(0),
                        start=start).history["total"][0]
    refined = refine(start, cloud, hand, CONFIG, generator=torch.Generator().manual_seed(3))
    assert len(refined) == len(start) and refined.hand == "shadow" and refined.object_id == SPHERE
    limits = hand.joint_limits
    assert bool(((refined.joints >= limits[:, 0]) & (refined.joints <= limits[:, 1])).all())
    assert bool(torch.isfinite(refined.translation).all() and torch.isfinite(refined.joints).all())
    index = nearest_contacts(problem, refined.rotation.double(), refined.translation.double(), refined.joints.double())
    _, after, _ = evaluate(problem, encode(refined.rotation, refined.translation, refined.joints, config), index)
    assert float(after.mean()) < 0.75 * float(before)  # 35 -> 19.5 in 30 steps when written
    again = refine(start, cloud, hand, CONFIG, generator=torch.Generator().manual_seed(3))
    assert torch.equal(again.translation, refined.translation) and torch.equal(again.joints, refined.joints)
    with pytest.raises(InvalidInputError, match="needs normals"):
        refine(start, cloud[:, :3], hand, CONFIG)
    with pytest.raises(InvalidInputError, match="hand 'allegro'"):
        refine(start, cloud, get_hand("allegro"), CONFIG)


def test_refined_wraps_a_generator():
    from equigrasp.methods.base import GraspGenerator, GraspSampler

    hand = get_hand("shadow")
    start = start_grasps(hand, n=4)
    wrapped = Refined(OracleGenerator(start), CONFIG, hand="shadow")
    cloud = sphere_cloud(1024).float()
    out = wrapped.sample(cloud, 4, generator=torch.Generator().manual_seed(0))
    assert len(out) == 4 and not torch.equal(out.translation, start.translation)
    with pytest.raises(InvalidInputError, match="pass hand="):
        Refined(OracleGenerator(start))
    assert isinstance(wrapped, GraspSampler) and not isinstance(wrapped, GraspGenerator)  # nothing to save


def test_energy_scores_are_minus_the_starting_energy_and_rank_hovering_hands_last():
    from equigrasp.data.synthesis.init import facing_pose
    from equigrasp.methods.refine import energy_scores

    hand, obj = get_hand("shadow"), load_object(SPHERE)
    cloud = sphere_cloud().float()
    R, t, q = facing_pose(hand, obj, standoff=0.005)
    away = torch.tensor([0.0, 0.03, 0.08])  # moved off the sphere along +x: the contacts hover
    grasps = Grasp("shadow", R.expand(3, -1, -1), t + away[:, None] * torch.tensor([1.0, 0, 0]),
                   q.expand(3, -1), hand.joint_names)
    scores = energy_scores(grasps, cloud, hand, CONFIG)
    assert scores.shape == (3,) and bool((scores[:-1] > scores[1:]).all()), scores
    # the same number as the synthesiser's energy at its start (no step taken)
    run = dataclasses.replace(CONFIG, batch_size=3, iterations=1)
    problem = SynthesisProblem.build(hand, CloudObject(cloud), run, torch.Generator().manual_seed(0))
    rotation, translation, joints = (v.double() for v in (grasps.rotation, grasps.translation, grasps.joints))
    contact_index = nearest_contacts(problem, rotation, translation, joints)
    _, energy, _ = evaluate(problem, encode(rotation, translation, joints, run).float(), contact_index)
    torch.testing.assert_close(scores, -energy.float(), rtol=1e-4, atol=1e-4)
    with pytest.raises(InvalidInputError, match="normals"):
        energy_scores(grasps, cloud[:, :3], hand, CONFIG)
    import equigrasp.methods.refine as refine_module

    refine_module.SCORE_CHUNK, chunk = 2, refine_module.SCORE_CHUNK  # 2 + 1: scored in two chunks
    try:
        torch.testing.assert_close(energy_scores(grasps, cloud, hand, CONFIG), scores)
    finally:
        refine_module.SCORE_CHUNK = chunk


def test_the_default_refinement_only_polishes_no_grasp_gets_worse():
    """REFINE_CONFIG never keeps a step that raises a grasp's energy (T = 1e-4), keeps each
    grasp's contacts and moves the hand by small steps: every grasp ends no worse than it began."""
    from equigrasp.methods.refine import REFINE_CONFIG

    hand = get_hand("shadow")
    start = start_grasps(hand)
    cloud = sphere_cloud(2048).float()
    obj = CloudObject(cloud)
    config = dataclasses.replace(REFINE_CONFIG, batch_size=len(start), num_object_points=256, iterations=40)
    problem = SynthesisProblem.build(hand, obj, config, torch.Generator().manual_seed(0))
    first = initial_state(problem, torch.Generator().manual_seed(1), start=start)
    result = synthesise(hand, obj, config, generator=torch.Generator().manual_seed(1), start=start, problem=problem)
    assert bool((result.energy <= first.energy + 1e-3).all()), (first.energy, result.energy)
    assert float(result.energy.mean()) < float(first.energy.mean())  # and it does polish
    moved = (result.translation - start.translation.double()).norm(dim=-1)
    # RMSProp's steps are ~step_size per coordinate on average over the batch: 40 of them
    assert float(moved.mean()) < 40 * REFINE_CONFIG.step_size * 3 ** 0.5

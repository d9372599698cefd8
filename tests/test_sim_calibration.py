"""Calibration of the shake test: cases whose verdict is known without the judge.

A wrapped power grasp passes; a hand far away and an object with no hand fail (and the object
then moves exactly as a free body under the push); a deep penetration is reported and failed;
moving object and grasp together by an SE(3) changes nothing; the verdict is deterministic.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry import random_rotation
from equigrasp.hands import get_hand
from equigrasp.objects import ObjectModel, load_object
from equigrasp.sim import DIRECTIONS, ShakeTest, build_scene
from equigrasp.sim.calibration import CYLINDER, wrapped_cylinder_grasp


@pytest.fixture(scope="module")
def scene():
    return build_scene(get_hand("shadow"), CYLINDER, "default")


@pytest.fixture(scope="module")
def wrapped(scene):
    return wrapped_cylinder_grasp(scene)


@pytest.fixture(scope="module")
def judge(scene):
    return ShakeTest(scene)


def _moved(T: np.ndarray, offset_root) -> np.ndarray:
    """T_object_root moved by ``offset_root`` (m) along the root's own axes."""
    out = T.copy()
    out[:3, 3] += T[:3, :3] @ np.asarray(offset_root, float)
    return out


@pytest.mark.parametrize("preset", ["default", "dexgraspbench"])
def test_wrapped_power_grasp_passes_with_margin(preset, scene, wrapped):
    local = scene if preset == "default" else build_scene(get_hand("shadow"), CYLINDER, preset)
    T, q = wrapped
    result = ShakeTest(local)(T, q)
    assert result.success and result.reason == "passed"
    assert result.passed.all()
    limit = local.config.translation_threshold
    assert result.displacements.max() < 0.5 * limit  # measured 2.3 mm (default), 2.4 mm (dexgraspbench)
    assert np.degrees(result.rotations.max()) < 5.0  # measured 1.9 deg, 1.6 deg
    assert result.penetration < 2e-3  # fingers closed onto the surface: ~0.6 mm
    fingers = {link for link in result.contact_links if link.endswith("distal")}
    # the grasp is closed onto the primitives' surface; dexgraspbench collides with Menagerie's
    # hand, whose index and ring fingertips then sit 2-4 mm off it (touching once squeezed)
    assert len(fingers) >= (4 if preset == "default" else 2)


def test_a_pregrasp_root_pose_moves_the_root_onto_the_grasp(judge, scene, wrapped):
    """BODex-style grasps start the wrist elsewhere: the root travels to the grasp pose while the
    fingers close (DexGraspBench's protocol). Starting at the grasp pose changes nothing; starting
    1 cm back still ends with root and palm where a fixed root holds them; a pregrasp root inside
    the object is rejected where the preset checks penetration at the pregrasp."""
    T, q = wrapped
    fixed = judge(T, q)
    palm = judge._data.mocap_pos[scene.palm_mocap].copy()
    same = judge(T, q, T_object_pregrasp_root=T.copy())
    assert same.success == fixed.success
    assert np.abs(same.displacements - fixed.displacements).max() < 1e-6
    back = judge(T, q, T_object_pregrasp_root=_moved(T, [0.0, 0.01, 0.0]))
    assert back.success
    assert np.allclose(judge._data.mocap_pos[scene.hand.mocap], T[:3, 3], atol=1e-12)
    assert np.allclose(judge._data.mocap_pos[scene.palm_mocap], palm, atol=1e-12)
    inside = _moved(T, [0.0, -0.04, 0.0])  # 4 cm toward the palm side: through the cylinder
    assert judge(T, q, T_object_pregrasp_root=inside).reason != "penetration"  # default: grasp pose only
    bench = ShakeTest(build_scene(get_hand("shadow"), CYLINDER, "dexgraspbench"))
    assert bench(T, q, T_object_pregrasp_root=inside).reason == "penetration"
    assert bench(T, q).reason == "passed"
    with pytest.raises(InvalidInputError, match="T_object_pregrasp_root must be a finite"):
        judge(T, q, T_object_pregrasp_root=np.eye(3))


def test_hand_far_from_object_fails_every_direction(judge, wrapped):
    T, q = wrapped
    far = _moved(T, [0.0, 0.10, 0.0])  # 10 cm back, away from the palm side
    result = judge(far, q)
    assert not result.success and result.reason == "push"
    assert not result.passed.any()
    assert result.penetration == 0.0 and result.contact_links == ()


def test_object_with_no_hand_falls_away_as_a_free_body(judge, scene, wrapped):
    T, q = wrapped
    gone = _moved(T, [0.0, 10.0, 0.0])  # the hand 10 m away: nothing touches the object
    result = judge(gone, q)
    assert not result.success and not result.passed.any()
    config = scene.config
    # every push fails at the first check; with the semi-implicit Euler step the free body has
    # moved a dt^2 n (n + 1) / 2 after n steps of push acceleration a, and has not turned
    n = config.check_steps
    expected = config.push_acceleration * config.timestep ** 2 * n * (n + 1) / 2
    for direction in result.directions:
        assert direction.time == pytest.approx(n * config.timestep)
        assert direction.displacement == pytest.approx(expected, rel=1e-9)
        assert direction.rotation < 1e-9
    assert result.closing_displacement < 1e-12


def test_deep_penetration_is_reported_and_failed(judge, wrapped):
    T, q = wrapped
    pushed_in = _moved(T, [0.0, -0.025, 0.0])  # palm 25 mm toward the cylinder (gap was 2 mm)
    result = judge(pushed_in, q)
    assert result.reason == "penetration" and not result.success
    assert 0.015 < result.penetration < 0.03  # the palm box is ~23 mm inside the cylinder
    assert np.isnan(result.displacements).all()
    slight = judge(_moved(T, [0.0, -0.004, 0.0]), q)  # ~2 mm in: measured, but simulated
    assert slight.reason != "penetration" and 1e-3 < slight.penetration < 1e-2


def test_moving_object_and_grasp_by_se3_keeps_the_verdict(judge, wrapped):
    T, q = wrapped
    base = judge(T, q)
    generator = torch.Generator().manual_seed(3)
    for _ in range(2):
        placed = np.eye(4)
        placed[:3, :3] = random_rotation(1, generator=generator)[0].double().numpy()
        placed[:3, 3] = (torch.rand(3, generator=generator, dtype=torch.float64) - 0.5).numpy()
        moved = judge(T, q, T_world_object=placed)
        assert moved.success == base.success
        assert np.array_equal(moved.passed, base.passed)
        assert np.allclose(moved.displacements, base.displacements, atol=5e-4)
        assert np.allclose(moved.rotations, base.rotations, atol=np.radians(0.5))
        assert moved.penetration == pytest.approx(base.penetration, abs=1e-6)


def test_rotating_the_object_mesh_permutes_the_directions(wrapped):
    """The object frame itself turned by a cube rotation (mesh and grasp moved together): the
    six pushes are the old six in another order, so per-direction outcomes permute."""
    T, q = wrapped
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # 120 deg about (1, 1, 1)
    G = np.eye(4)
    G[:3, :3], G[:3, 3] = R, [0.03, -0.02, 0.01]
    mesh = load_object(CYLINDER).mesh.copy()
    mesh.apply_transform(G)
    turned = ShakeTest(build_scene(get_hand("shadow"), ObjectModel("test/turned_cylinder", mesh), "default"))
    base = ShakeTest(build_scene(get_hand("shadow"), CYLINDER, "default"))(T, q)
    result = turned(G @ T, q)
    vectors = {name: np.array(d) for name, d in DIRECTIONS}
    old_index = {name: i for i, (name, _) in enumerate(DIRECTIONS)}
    for i, (name, d) in enumerate(DIRECTIONS):
        old = R.T @ np.array(d)
        match = next(n for n, v in vectors.items() if np.allclose(v, old))
        assert result.passed[i] == base.passed[old_index[match]]
        assert abs(result.displacements[i] - base.displacements[old_index[match]]) < 5e-4
    assert result.success == base.success


def test_verdict_is_deterministic_and_independent_of_history(scene, judge, wrapped):
    T, q = wrapped
    first = judge(T, q)
    judge(_moved(T, [0.0, 0.05, 0.01]), q)  # something else in between
    again = judge(T, q)
    fresh = ShakeTest(scene)(T, q)
    assert first == again == fresh  # dataclass equality: every float identical


def test_shared_closing_equals_a_fresh_simulation_per_direction(scene, wrapped):
    T, q = wrapped
    for T_case in (T, _moved(T, [0.004, 0.006, 0.0])):
        shared = ShakeTest(scene)(T_case, q)
        separate = ShakeTest(scene, share_closing=False)(T_case, q)
        assert shared == separate

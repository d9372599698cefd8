"""Many grasps at once: the process pool (and Ray, when installed) give the serial verdicts."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand
from equigrasp.sim import build_scene, judge_grasps, judge_tasks
from equigrasp.sim.calibration import CYLINDER, wrapped_cylinder_grasp
from equigrasp.sim.pool import grasp_tasks


@pytest.fixture(scope="module")
def grasps():
    """Four grasps: the wrapped power grasp, two shifted copies and one far away."""
    hand = get_hand("shadow")
    T, q = wrapped_cylinder_grasp(build_scene(hand, CYLINDER))
    offsets = [[0, 0, 0], [0.004, 0.003, 0.0], [0.0, 0.0, 0.012], [0.0, 0.1, 0.0]]
    Ts = np.stack([T] * 4)
    Ts[:, :3, 3] += np.einsum("ij,bj->bi", T[:3, :3], np.array(offsets, float))
    return Grasp("shadow", torch.from_numpy(Ts[:, :3, :3]).float(), torch.from_numpy(Ts[:, :3, 3]).float(),
                 torch.from_numpy(np.stack([q] * 4)).float(), hand.joint_names, object_id=CYLINDER)


@pytest.fixture(scope="module")
def serial(grasps):
    return judge_grasps(grasps, CYLINDER, backend="serial")


def test_process_pool_gives_the_serial_verdicts(grasps, serial):
    seen = []
    pooled = judge_grasps(grasps, CYLINDER, backend="process", workers=2,
                          progress=lambda done, total: seen.append((done, total)))
    assert pooled == serial  # identical floats, input order kept
    assert seen[-1] == (4, 4)
    assert serial[0].success and not serial[3].success


def test_spawned_workers_give_the_same_verdicts(grasps, serial):
    pooled = judge_grasps(grasps[:2], CYLINDER, backend="process", workers=2, start_method="spawn")
    assert pooled == serial[:2]


def test_grasps_of_another_hand_or_order_are_refused(grasps):
    scene = build_scene(get_hand("shadow"), CYLINDER)
    with pytest.raises(InvalidInputError, match="hand"):
        grasp_tasks(Grasp("allegro", grasps.rotation, grasps.translation, grasps.joints,
                          grasps.joint_names), scene)
    with pytest.raises(InvalidInputError, match="backend"):
        judge_tasks(scene, grasp_tasks(grasps, scene), backend="threads")


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed (equigrasp[distributed])")
def test_ray_backend_gives_the_serial_verdicts(grasps, serial):
    import ray

    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    try:
        assert judge_grasps(grasps, CYLINDER, backend="ray") == serial
    finally:
        ray.shutdown()

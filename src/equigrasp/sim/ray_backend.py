"""Shake tests as Ray tasks: the scene goes to the object store once, grasps go in chunks.

Used by :func:`equigrasp.sim.pool.judge_tasks` with ``backend="ray"``. Ray is optional
(``equigrasp[distributed]``); nothing here imports it until called.
"""

from __future__ import annotations

from collections.abc import Sequence

from equigrasp.sim.scene import Scene
from equigrasp.sim.shake import ShakeResult, ShakeTest


def judge_with_ray(scene: Scene, tasks: Sequence, *, address: str | None = None,
                   max_in_flight: int | None = None, chunk: int = 8) -> list[ShakeResult]:
    """Judge ``tasks`` (see :data:`equigrasp.sim.pool.Task`) as Ray tasks; results in input order.

    Args:
        address: None starts (or joins the already initialised) local Ray; otherwise a cluster
            address passed to ``ray.init``.
        max_in_flight: at most this many chunks run at once (default: no limit, Ray schedules
            one per free CPU).
        chunk: grasps per Ray task (amortises task overhead, ~1 ms each).
    """
    from equigrasp.sim.pool import require_ray

    ray = require_ray()
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, logging_level="ERROR")
    remote = ray.remote(num_cpus=1)(_judge_chunk)
    scene_ref = ray.put(scene)
    chunks = [list(tasks[i:i + chunk]) for i in range(0, len(tasks), chunk)]
    pending, results = [], {}
    for index, part in enumerate(chunks):
        if max_in_flight is not None and len(pending) >= max_in_flight:
            _collect(ray, pending, results, wait_for=1)
        pending.append((remote.remote(scene_ref, part), index))
    _collect(ray, pending, results, wait_for=len(pending))
    return [r for index in range(len(chunks)) for r in results[index]]


def _collect(ray, pending: list, results: dict, wait_for: int) -> None:
    refs = [ref for ref, _ in pending]
    done, _ = ray.wait(refs, num_returns=wait_for)
    finished = {ref for ref in done}
    for ref, index in list(pending):
        if ref in finished:
            results[index] = ray.get(ref)
            pending.remove((ref, index))


def _judge_chunk(scene: Scene, tasks: list) -> list[ShakeResult]:
    from equigrasp.sim.pool import _judge

    judge = ShakeTest(scene)
    return [_judge(judge, task) for task in tasks]

"""Benchmark: shake-test throughput for ShadowHand grasps on a process pool (not a test).

Run: ``python bench/judge_bench.py [--grasps 120] [--workers 2] [--preset default]``.

Grasps: the calibration power grasp on the 12 cm cylinder (``equigrasp.sim.calibration``), and
perturbed copies of it (root moved by N(0, 4 mm) per axis and turned by N(0, 3 deg), joints
moved by N(0, 0.05 rad); fixed seed) so that both passing grasps (all six pushes simulated for
the whole push time) and failing ones (pushes stop at the first failed check) are timed. Prints
grasps per second end to end (pool start-up included) for the all-passing set and the mixed set,
the CPU time one grasp takes in this process (which other work on the machine does not inflate
much) and the load average before the run, since other work slows the end-to-end figure.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from scipy.spatial.transform import Rotation

from equigrasp.hands import get_hand
from equigrasp.sim import ShakeTest, build_scene, judge_tasks
from equigrasp.sim.calibration import CYLINDER, wrapped_cylinder_grasp


def perturbed(T: np.ndarray, q: np.ndarray, count: int, rng: np.random.Generator) -> list[tuple]:
    tasks = []
    for _ in range(count):
        noisy = T.copy()
        noisy[:3, :3] = Rotation.from_rotvec(rng.normal(0, np.radians(3), 3)).as_matrix() @ T[:3, :3]
        noisy[:3, 3] += rng.normal(0, 0.004, 3)
        tasks.append((noisy, q + rng.normal(0, 0.05, q.shape), None, None, None))
    return tasks


def rate(scene, tasks, workers: int) -> tuple[float, float]:
    start = time.perf_counter()
    results = judge_tasks(scene, tasks, backend="process" if workers > 1 else "serial", workers=workers)
    elapsed = time.perf_counter() - start
    return len(tasks) / elapsed, float(np.mean([r.success for r in results]))


def cpu_ms(scene, tasks) -> float:
    judge = ShakeTest(scene)
    start = time.process_time()
    for T, q, *_ in tasks:
        judge(T, q)
    return 1e3 * (time.process_time() - start) / len(tasks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=120)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--preset", default="default")
    args = parser.parse_args()
    scene = build_scene(get_hand("shadow"), CYLINDER, args.preset)
    T, q = wrapped_cylinder_grasp(scene)
    passing = [(T, q, None, None, None)] * args.grasps
    mixed = perturbed(T, q, args.grasps, np.random.default_rng(0))
    print(f"shadow on {CYLINDER}, preset {args.preset!r}, {args.workers} worker(s), {args.grasps} grasps per set, "
          f"load average before {os.getloadavg()[0]:.2f}")
    for label, tasks in (("all passing", passing), ("mixed", mixed)):
        per_second, success = rate(scene, tasks, args.workers)
        cpu = cpu_ms(scene, tasks[:20])
        print(f"  {label:12s}: {per_second:5.1f} grasps/s end to end (success rate {success:.2f}); "
              f"{cpu:5.0f} ms CPU per grasp in one process, i.e. {args.workers * 1e3 / cpu:5.1f} grasps/s "
              f"on {args.workers} free cores")


if __name__ == "__main__":
    main()

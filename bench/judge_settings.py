"""Why the default preset's settings: how verdicts change when one setting changes (not a test).

Run: ``python bench/judge_settings.py [--placements 240]`` (about 5 minutes on 2 cores).

Grasps: the open ShadowHand placed around the 12 cm cylinder at random picks from a grid of
placements (palm gap, height, offset, tilt, thumb targets; fixed seed; placements that already
penetrate are skipped), fingers closed onto the pinned cylinder with ``close_fingers`` under the
default preset. Each grasp is then judged with the default preset and with one setting changed;
the table gives the success rate, the agreement with the default verdict (per grasp and per
direction) and the CPU time per grasp. docs/evaluation.md quotes these figures.
"""

from __future__ import annotations

import argparse
import itertools
import time
from multiprocessing import Pool

import numpy as np

VARIANTS = {
    "default": {},
    "timestep 2 ms": {"timestep": 0.002},
    "timestep 6 ms": {"timestep": 0.006},
    "noslip 2": {"noslip_iterations": 2},
    "pyramidal cone": {"cone": "pyramidal"},
    "impratio 1": {"impratio": 1.0},
    "MuJoCo default solref/solimp": {"solref": None, "solimp": None},
    "friction 1.0": {"friction": (1.0, 0.02, 0.0001)},
    "density 1000": {"object_density": 1000.0},
    "density 200": {"object_density": 200.0},
    "mass 0.1 kg": {"object_mass": 0.1},
    "object free while closing": {"hold_object": False},
}
GRID = list(itertools.product([0.002, 0.006, 0.012], [0.33, 0.35, 0.37, 0.39], [-0.02, 0.0, 0.02],
                              [-30, -15, 0, 15, 30], [-0.5, 0.0, 0.5, 1.0], [0.0, 0.5]))
_STATE: dict = {}


def _setup() -> None:
    from equigrasp.hands import get_hand
    from equigrasp.sim import ShakeTest, build_scene, get_preset
    from equigrasp.sim.calibration import CYLINDER

    hand = get_hand("shadow")
    _STATE["judges"] = {name: ShakeTest(build_scene(hand, CYLINDER, get_preset("default").replace(**change)))
                        for name, change in VARIANTS.items()}


def _judge(placement) -> dict | None:
    import mujoco

    from equigrasp.sim.calibration import (
        cylinder_placement,
        power_grasp_targets,
        wrapped_cylinder_grasp,
    )
    from equigrasp.sim.placement import hand_object_contacts, place

    gap, height, shift, tilt, thumb_rotation, thumb_twist = placement
    judges = _STATE["judges"]
    scene = judges["default"].scene
    T = cylinder_placement(gap, height, shift, tilt)
    data = mujoco.MjData(scene.model)
    open_hand = np.zeros(len(scene.joint_names))
    place(scene, data, np.eye(4), T, open_hand, open_hand)
    if hand_object_contacts(scene, data, 0.0)[0] > 0:
        return None
    T, q = wrapped_cylinder_grasp(scene, T, power_grasp_targets(scene.joint_names, thumb_rotation, thumb_twist))
    out = {}
    for name, judge in judges.items():
        start = time.process_time()
        result = judge(T, q)
        out[name] = (result.passed, time.process_time() - start)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--placements", type=int, default=240)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    picks = [GRID[i] for i in rng.choice(len(GRID), args.placements, replace=False)]
    with Pool(2, initializer=_setup) as pool:
        rows = [r for r in pool.map(_judge, picks) if r is not None]
    base = np.array([r["default"][0] for r in rows])
    print(f"{len(rows)} closed grasps (of {len(picks)} placements; the others penetrated when open)")
    print(f"{'variant':30s} success  agree/grasp  agree/direction  cpu ms/grasp")
    for name in VARIANTS:
        passed = np.array([r[name][0] for r in rows])
        seconds = np.array([r[name][1] for r in rows])
        print(f"{name:30s} {passed.all(1).mean():6.3f}  {np.mean(passed.all(1) == base.all(1)):10.3f}  "
              f"{np.mean(passed == base):14.3f}  {1e3 * seconds.mean():11.0f}")


if __name__ == "__main__":
    main()

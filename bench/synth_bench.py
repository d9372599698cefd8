"""Time per annealing iteration of DexGraspNet-style synthesis, with a per-stage profile.

    python bench/synth_bench.py [--hand shadow] [--object primitives/sphere_r040]
                                [--batch 64 500] [--iterations 10] [--seed 0]
                                [--self-penetration primitive|keypoint]

For each batch size: seconds per iteration (after one warm-up step), the share of each stage
(fk, contacts (gather + closest-point normals), fc, dis, pen, spen, joints, backward, other),
and the time DexGraspNet's own schedule (6000 iterations) would take per object and per grasp.
"""

from __future__ import annotations

import argparse
import time

import torch

from equigrasp.data.synthesis import SynthesisConfig, SynthesisProblem
from equigrasp.data.synthesis.optimise import anneal_step, initial_state
from equigrasp.hands import get_hand
from equigrasp.objects import load_object


def bench(hand, obj, batch: int, iterations: int, seed: int, self_penetration: str = "primitive") -> dict:
    cfg = SynthesisConfig(batch_size=batch, self_penetration=self_penetration)
    g = torch.Generator().manual_seed(seed)
    problem = SynthesisProblem.build(hand, obj, cfg, g)
    state = initial_state(problem, g)
    anneal_step(problem, state, 0, g)  # warm-up
    timings: dict[str, float] = {}
    start = time.perf_counter()
    for step in range(1, iterations + 1):
        anneal_step(problem, state, step, g, timings)
    wall = time.perf_counter() - start
    timings["other"] = wall - sum(timings.values())
    per_iter = wall / iterations
    return {"batch": batch, "s_per_iter": per_iter, "profile": {k: v / wall for k, v in timings.items()},
            "dexgraspnet_schedule_s": per_iter * 6000, "s_per_grasp": per_iter * 6000 / batch}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--object", default="primitives/sphere_r040")
    parser.add_argument("--batch", type=int, nargs="+", default=[64, 500])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--self-penetration", default="primitive", choices=["primitive", "keypoint"])
    args = parser.parse_args()
    hand, obj = get_hand(args.hand), load_object(args.object)
    print(f"hand {args.hand}, object {args.object}, torch threads {torch.get_num_threads()}")
    for batch in args.batch:
        r = bench(hand, obj, batch, args.iterations, args.seed, args.self_penetration)
        shares = ", ".join(f"{k} {100 * v:.0f}%" for k, v in sorted(r["profile"].items(), key=lambda kv: -kv[1]))
        print(f"B={batch}: {1000 * r['s_per_iter']:.1f} ms/iter; 6000 iters = {r['dexgraspnet_schedule_s']:.0f} s "
              f"= {r['s_per_grasp']:.2f} s per raw grasp ({1 / r['s_per_grasp']:.2f} raw grasps/s)")
        print(f"  profile: {shares}")


if __name__ == "__main__":
    main()

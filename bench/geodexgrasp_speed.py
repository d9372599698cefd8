"""Sampling speed of a trained GeoDexGrasp: 256 grasps for one cloud, encoder included.

    python bench/geodexgrasp_speed.py --model geodexgrasp-shadow --threads 1

DPM-Solver++ with 10 steps (the default), DDPM with 100 and DPM-Solver++ with 1 (which leaves
the fixed cost: encoder, IPDF, tokens); the best of 3 runs each, after a warm-up.
"""

from __future__ import annotations

import argparse
import time

import torch

from equigrasp.objects import load_object
from equigrasp.pretrained import load


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--model", default="geodexgrasp-shadow")
    parser.add_argument("--object", default="primitives/cylinder_r030_h120")
    parser.add_argument("--n", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = load(args.model)
    points, normals = load_object(args.object).sample_surface(model.config.num_points,
                                                              generator=torch.Generator().manual_seed(0))
    cloud = torch.cat([points.float(), normals.float()], 1)
    model.sample(cloud, 8)
    for sampler, steps in (("dpmsolver++", 10), ("ddpm", 100), ("dpmsolver++", 1)):
        times = []
        for _ in range(3):
            start = time.perf_counter()
            model.sample(cloud, args.n, sampler=sampler, steps=steps)
            times.append(time.perf_counter() - start)
        print(f"{sampler} {steps} steps: {min(times):.3f} s for {args.n}, {args.n / min(times):.0f} grasps/s "
              f"({args.threads} threads)", flush=True)


if __name__ == "__main__":
    main()

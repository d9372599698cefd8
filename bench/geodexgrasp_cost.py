"""Parameter counts and time per training step / per sample call of a GeoDexGrasp config.

    python bench/geodexgrasp_cost.py [--config FILE.json] [--batch 64] [--samples 256] [--threads 1]

Uses random grasps and a primitive's cloud (the cost does not depend on the data). A training
step is timed with the frozen encoder's features precomputed (as `equigrasp train --encoder`
does) and, separately, the encoder forward for one batch of clouds.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from equigrasp.geometry.so3 import random_rotation
from equigrasp.grasp import Grasp
from equigrasp.methods.coupled import CoupledDiffusion
from equigrasp.methods.geodexgrasp import GeoDexGrasp
from equigrasp.objects import load_object


def count(module) -> int:
    return sum(p.numel() for p in module.parameters()) if module is not None else 0


def timed(fn, repeat: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - start) / repeat


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--config", default=None)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--samples", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    fields = json.load(open(args.config)) if args.config else {}
    model_class = CoupledDiffusion if fields.get("coupled") else GeoDexGrasp  # the coupled baseline's configs say so
    config = model_class.config_class.from_dict(fields)
    model = model_class(config)
    hand = model.hand
    g = torch.Generator().manual_seed(0)
    points, normals = load_object("primitives/cylinder_r030_h120").sample_surface(config.num_points, generator=g)
    points, normals = points.float(), normals.float()
    B = args.batch
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    grasp = Grasp(config.hand, random_rotation(B, generator=g), 0.1 * torch.randn(B, 3, generator=g),
                  lo + (hi - lo) * torch.rand(B, hand.dof, generator=g), tuple(hand.joint_names))
    cloud_batch = points.expand(B, -1, -1).contiguous()
    model.fit_normalizer(cloud_batch, grasp)
    with torch.no_grad():
        features = model.features(cloud_batch)
    report = {"config": args.config or "default", "threads": args.threads, "batch": B,
              "parameters": {"total": count(model), "encoder": count(model.encoder), "ipdf": count(model.ipdf),
                             "directions": count(model.direction_head), "denoiser": count(model.denoiser)}}
    batch = {"points": cloud_batch, "normals": normals.expand(B, -1, -1).contiguous(), "grasp": grasp,
             "features": features, "step": 10_000}

    def step(stage):
        batch.update(stage=stage, generator=torch.Generator().manual_seed(1))
        loss, _ = model.loss(batch)
        loss.backward()

    for stage in ("rotation", "pose", "joint"):
        if stage not in model.stages:
            continue
        report[f"seconds_per_step_{stage}"] = timed(lambda s=stage: step(s), args.repeat)
    with torch.no_grad():
        report["seconds_encoder_forward_batch"] = timed(lambda: model.features(cloud_batch), 1)
    cloud = torch.cat([points, normals], dim=1)
    report[f"seconds_sample_{args.samples}"] = timed(
        lambda: model.sample(cloud, args.samples, generator=torch.Generator().manual_seed(0)), args.repeat)
    report["grasps_per_second"] = args.samples / report[f"seconds_sample_{args.samples}"]
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

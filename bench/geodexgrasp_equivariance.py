"""Equivariance of a trained GeoDexGrasp on a split's objects (issue 6's targets).

    python bench/geodexgrasp_equivariance.py --model geodexgrasp-shadow --data datasets/shadow-v1 \
        --split test --transforms 10 --n 64

Per object, under ``--transforms`` random rotations Q (and translations) of its cloud:

* the wrist-density residual: max |log p(Q R | Q X) - log p(R | X)| over ``--n`` rotations R
  (Haar) in float32, i.e. how equivariant the IPDF density is (target <= 1e-4);
* the sampled grasps mapped back into the object frame against the unmoved samples, same seed
  (:mod:`equigrasp.eval.equivariance`): rotation residual (deg), translation residual (mm), and
  the joint deviation (rad), i.e. how invariant the joint model is (target <= 1e-5).

Prints one JSON line per object and the maxima over objects.
"""

from __future__ import annotations

import argparse
import json

import torch

from equigrasp.data.dataset import GraspDataset
from equigrasp.eval.equivariance import (
    EquivarianceConfig,
    measure_equivariance,
    random_transforms,
)
from equigrasp.geometry.so3 import random_rotation
from equigrasp.objects import load_object
from equigrasp.pretrained import load


def density_residual(model, cloud: torch.Tensor, transforms, n: int, seed: int) -> float:
    """max |log p(Q R | Q X) - log p(R | X)| over n Haar rotations and the transforms' rotations."""
    with torch.no_grad():
        points = cloud[None, :, :3]
        features = model.features(points)
        R = random_rotation(n, generator=torch.Generator().manual_seed(seed))
        base = model.ipdf.log_prob(model.xi(features, model.directions(features, points)), None, R[None])
        worst = 0.0
        for k in range(len(transforms.rotation)):
            Q, t = transforms.rotation[k].float(), transforms.translation[k].float()
            moved = points @ Q.T + t
            f = model.features(moved)
            other = model.ipdf.log_prob(model.xi(f, model.directions(f, moved)), None, (Q @ R)[None])
            worst = max(worst, float((other - base).abs().max()))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--model", default="geodexgrasp-shadow")
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="test")
    parser.add_argument("--transforms", type=int, default=10)
    parser.add_argument("--n", type=int, default=64)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = load(args.model)
    ids = sorted(GraspDataset(args.data, args.split, num_points=16, passed_only=False).grasps_per_object())
    worst = {"density_residual": 0.0, "rotation_residual_deg": 0.0, "translation_residual_mm": 0.0,
             "joint_deviation_rad": 0.0}
    for k, object_id in enumerate(ids):
        p, nrm = load_object(object_id).sample_surface(model.config.num_points, generator=torch.Generator().manual_seed(k))
        cloud = torch.cat([p.float(), torch.nn.functional.normalize(nrm.float(), dim=-1)], dim=1)
        config = EquivarianceConfig(transforms=args.transforms, transform_seed=k, sample_seed=k)
        result = measure_equivariance(model, cloud, args.n, config)
        row = {"object": object_id,
               "density_residual": density_residual(model, cloud, random_transforms(config), args.n, k),
               "rotation_residual_deg": result["rotation_deg"]["max"],
               "translation_residual_mm": 1000 * result["translation_m"]["max"],
               "joint_deviation_rad": result["joint_rad"]["max"]}
        for key in worst:
            worst[key] = max(worst[key], row[key])
        print(json.dumps(row), flush=True)
    print(json.dumps({"objects": len(ids), "transforms": args.transforms, "n": args.n, "max": worst}))


if __name__ == "__main__":
    main()

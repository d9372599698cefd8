"""Judge a trained model on a dataset split's objects (the split's passed grasps as references).

    python bench/eval_model.py --model runs/gdg/model --data datasets/shadow-v1 --split test \
        --n 32 --out runs/gdg/eval-test [--preset default] [--workers 1]

Writes report.json / report.md (equigrasp.eval) and prints the summary line.
"""

from __future__ import annotations

import argparse
import json

import torch

import equigrasp
from equigrasp.data.dataset import GraspDataset
from equigrasp.eval.evaluate import EvalConfig, evaluate
from equigrasp.eval.shake import shake_judge


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--model", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="test")
    parser.add_argument("--n", type=int, default=32)
    parser.add_argument("--preset", default="default")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = equigrasp.load(args.model)  # GeoDexGrasp or the coupled baseline
    dataset = GraspDataset(args.data, args.split, num_points=16, passed_only=True)
    objects = sorted(dataset.grasps_per_object())
    counts = dataset.grasps_per_object()
    references = {i: dataset.object_grasps(i) for i in objects if counts[i] > 0}  # none for objects without passes
    report = evaluate(model, objects, judge=shake_judge(args.preset, workers=args.workers), n=args.n,
                      references=references, method="geodexgrasp",
                      config=EvalConfig(cloud_points=model.config.num_points, cloud_normals=True),
                      settings={"model": args.model, "data": args.data, "split": args.split})
    report.write(args.out)
    keys = ("n_objects", "n_grasps", "success_rate", "penetration_mean_mm", "joint_std_rad",
            "rotation_diversity_deg", "emd", "sample_time_per_grasp_s")
    print(json.dumps({k: report.summary.get(k) for k in keys}, indent=1))


if __name__ == "__main__":
    main()

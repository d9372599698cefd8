"""Does ``equigrasp sample``'s score rank grasps? Success of the top quarter against all grasps.

    python bench/score_ranking.py [--model geodexgrasp-shadow] [--data datasets/shadow-v1] [--n 64]

For every test object of the dataset: sample ``--n`` grasps from a 1024-point cloud, score them
(minus the grasp energy against the cloud, as ``sample`` does), judge them all (default preset),
and pool. Prints the success rate of all grasps, of the best-scored quarter and of the worst
quarter, and the ROC AUC of the score as a predictor of success (0.5: no better than chance).
"""

import argparse
import json
import sys

import numpy as np
import torch


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Probability that a random passing grasp outscores a random failing one (ties count half)."""
    pos, neg = scores[labels], scores[~labels]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    greater = (pos[:, None] > neg[None, :]).mean()
    ties = (pos[:, None] == neg[None, :]).mean()
    return float(greater + 0.5 * ties)


def main() -> int:
    from equigrasp.api import judge, model_points, sample_for
    from equigrasp.data.dataset import load_splits
    from equigrasp.objects.inputs import load_input
    from equigrasp.pretrained import load

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default="geodexgrasp-shadow")
    parser.add_argument("--data", default="datasets/shadow-v1")
    parser.add_argument("--n", type=int, default=64)
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parser.parse_args()

    model = load(args.model)
    objects = load_splits(args.data)["test"]
    scores, success = [], []
    for i, object_id in enumerate(objects):
        generator = torch.Generator().manual_seed(i)
        given = load_input(object_id, points=model_points(model), generator=generator)
        grasps, _ = sample_for(model, given, args.n, generator)
        report = judge(grasps, given.object, method=args.model)
        scores.append(grasps.scores.numpy())
        success.append(np.asarray(report.objects[0].per_grasp["success"], bool))
        print(f"{object_id}: {success[-1].mean():.3f} of {args.n} pass", file=sys.stderr)
    quarter = max(args.n // 4, 1)  # each object's grasps are already best score first
    figures = {
        "model": args.model, "objects": len(objects), "grasps_per_object": args.n,
        "success_all": float(np.concatenate(success).mean()),
        "success_best_quarter": float(np.concatenate([s[:quarter] for s in success]).mean()),
        "success_worst_quarter": float(np.concatenate([s[-quarter:] for s in success]).mean()),
        "auc_within_objects": float(np.nanmean([auc(sc, su) for sc, su in zip(scores, success, strict=True)])),
    }
    print(json.dumps(figures, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(figures, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

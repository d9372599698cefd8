"""Does ranking pick grasps that hold? Success of the top 8 of 256 samples per object, ranked three ways.

    python bench/evaluator_bench.py --evaluator evaluator-shadow --samples datasets/shadow-v1-samples \
        [--split test] [--k 8] [--out figures.json]

``--samples`` is a folder of a model's judged samples (``bench/judged_samples.py``): every
object's samples were judged once (``default`` preset, plus ``dexgraspbench`` where stored), so
the top ``--k`` of each ranking is read off the stored verdicts, with no new simulation; where a
shard's ``dexgraspbench`` verdicts were made by an earlier version of that preset
(:func:`~equigrasp.data.labels.stale_reasons`), the top ``--k`` are judged with the current one. Rankings,
on the cloud the model sampled from (the dataset cloud, the model's ``num_points``, seed 0):

* ``none``: the samples in the model's order (its first ``k``; the expected success of any ``k``);
* ``energy``: minus the synthesis energy against the cloud (what ``sample --rank energy`` sorts by);
* ``evaluator``: the grasp evaluator's probability of passing (``sample --rank evaluator``);
* ``evaluator+energy``: the sum of the two, each standardised within the object (the energy
  weighted by ``--energy-weight``): the evaluator prefers deep grasps, the energy penalises them;
* ``best possible``: ``min(1, passes / k)`` (a ranking that knew the verdicts).

Prints a Markdown table (success and clean success, penetration <= 5 mm, of the top ``k``; the
dexgraspbench verdict of the same grasps) pooled over the objects of ``--split``, the evaluator's
ROC AUC within objects, and the evaluator's time per grasp. ``--polish STEPS`` adds each
ranking's top ``k`` polished against the cloud (:func:`equigrasp.methods.refine.refine`) and
judged again (both presets): rank first, then polish only the few grasps that are kept.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch

CLEAN_M = 0.005


def main() -> int:
    from equigrasp.api import ENERGY_WEIGHT, combined_scores
    from equigrasp.data.dataset import ObjectClouds, load_splits
    from equigrasp.data.labels import stale_reasons
    from equigrasp.sim import judge_grasps
    from equigrasp.data.shards import load_index, read_shard
    from equigrasp.hands import get_hand
    from equigrasp.methods.evaluator_training import auc_within
    from equigrasp.methods.refine import energy_scores
    from equigrasp.pretrained import load_evaluator

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--evaluator", default="evaluator-shadow")
    parser.add_argument("--samples", default="datasets/shadow-v1-samples")
    parser.add_argument("--split", default="test")
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--points", type=int, default=2048, help="cloud points the model sampled from (2048)")
    parser.add_argument("--polish", type=int, default=0, help="also polish each top k this many steps and judge")
    parser.add_argument("--energy-weight", type=float, default=None,
                        help="weight of the standardised energy score in the evaluator+energy ranking "
                             "(default: sample's, api.ENERGY_WEIGHT)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    args.energy_weight = ENERGY_WEIGHT if args.energy_weight is None else args.energy_weight
    torch.set_num_threads(1)

    evaluator = load_evaluator(args.evaluator)
    index = load_index(args.samples)["objects"]
    ids = [i for i in sorted(load_splits(args.samples)[args.split]) if i in index]
    clouds = ObjectClouds(None, args.points)
    hand = get_hand(evaluator.config.hand)
    names = ("none", "energy", "evaluator", "evaluator+energy")
    rows = {name: {"success": [], "clean": [], "dexgraspbench": [], "penetration": []}
            for name in names + tuple(f"{n}+polish" for n in names if args.polish)}
    best, all_success, aucs = [], [], {"energy": ([], [], []), "evaluator": ([], [], []),
                                       "evaluator+energy": ([], [], [])}
    seconds, scored = 0.0, 0
    for object_id in ids:
        shard = read_shard(f"{args.samples}/{index[object_id]['file']}")
        points, normals = clouds.full(object_id)
        cloud = torch.cat([points, normals], dim=1)
        grasps, success = shard.grasp, shard.success
        pen = shard.metrics["penetration"]
        stale = stale_reasons(shard, "dexgraspbench") != ()
        dgb = (np.full(len(success), np.nan) if stale
               else shard.metrics["judge_dexgraspbench"].astype(float))
        start = time.perf_counter()
        scores = {"evaluator": evaluator.score(cloud, grasps).numpy()}
        seconds += time.perf_counter() - start
        scored += len(grasps)
        scores["energy"] = energy_scores(grasps, cloud, hand, generator=torch.Generator().manual_seed(0)).numpy()
        scores["none"] = -np.arange(len(grasps), dtype=np.float64)
        # what `sample --rank evaluator+energy` sorts by, at --energy-weight
        scores["evaluator+energy"] = combined_scores(torch.from_numpy(scores["evaluator"]),
                                                     torch.from_numpy(scores["energy"]), args.energy_weight).numpy()
        for name, s in scores.items():
            top = np.argsort(-s, kind="stable")[:args.k]
            if stale:
                todo = [int(i) for i in top if not np.isfinite(dgb[i])]
                if todo:
                    dgb[todo] = [r.success for r in judge_grasps(grasps[todo], object_id, "dexgraspbench",
                                                                hand=hand, backend="serial")]
            rows[name]["success"].append(success[top].mean())
            rows[name]["clean"].append((success[top] & (pen[top] <= CLEAN_M)).mean())
            rows[name]["dexgraspbench"].append(np.nanmean(dgb[top]) if np.isfinite(dgb).any() else np.nan)
            rows[name]["penetration"].append(1e3 * pen[top].mean())
            if name in aucs:
                for part, value in zip(aucs[name], (s, success, [object_id] * len(s))):
                    part.extend(np.asarray(value).tolist())
            if args.polish:
                polished = polish(grasps[top.tolist()], cloud, hand, args.polish)
                for key, value in judged(polished, object_id, hand).items():
                    rows[f"{name}+polish"][key].append(value)
        best.append(min(1.0, success.sum() / args.k))
        all_success.append(success.mean())
    figures = {name: {k: float(np.nanmean(v)) for k, v in row.items()} for name, row in rows.items()}
    figures["best_possible"] = {"success": float(np.mean(best))}
    figures["all_samples"] = {"success": float(np.mean(all_success))}
    for name, (s, y, g) in aucs.items():
        figures[name]["auc"] = auc_within(np.array(s), np.array(y, dtype=float), g)
    figures["evaluator_ms_per_grasp"] = 1e3 * seconds / max(1, scored)
    figures["objects"] = len(ids)
    print(f"{args.split}: {len(ids)} objects, top {args.k} of each object's {len(grasps)} samples")
    print("| ranking | success | clean | dexgraspbench | penetration (mm) | AUC within objects |")
    print("|---|---|---|---|---|---|")
    for name in rows:
        f = figures[name]
        auc = f"{f['auc']:.3f}" if "auc" in f else "-"
        print(f"| {name} | {100 * f['success']:.1f} % | {100 * f['clean']:.1f} % | {100 * f['dexgraspbench']:.1f} % | "
              f"{f['penetration']:.2f} | {auc} |")
    print(f"| best possible | {100 * figures['best_possible']['success']:.1f} % | | | | |")
    print(f"all samples: {100 * figures['all_samples']['success']:.1f} %; evaluator "
          f"{figures['evaluator_ms_per_grasp']:.2f} ms per grasp")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(figures, f, indent=1)
    return 0


def polish(grasps, cloud, hand, steps: int):
    import dataclasses

    from equigrasp.methods.refine import REFINE_CONFIG, refine

    config = dataclasses.replace(REFINE_CONFIG, iterations=steps)
    return refine(grasps, cloud, hand, config, generator=torch.Generator().manual_seed(0))


def judged(grasps, object_id: str, hand) -> dict:
    from equigrasp.sim import judge_grasps

    default = judge_grasps(grasps, object_id, "default", hand=hand, backend="serial")
    dgb = judge_grasps(grasps, object_id, "dexgraspbench", hand=hand, backend="serial")
    ok = np.array([v.success for v in default])
    pen = np.array([v.penetration for v in default])
    return {"success": ok.mean(), "clean": (ok & (pen <= CLEAN_M)).mean(),
            "dexgraspbench": np.mean([v.success for v in dgb]), "penetration": 1e3 * pen.mean()}


if __name__ == "__main__":
    sys.exit(main())

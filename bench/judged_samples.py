"""A dataset folder of a model's own samples, judged: what the grasp evaluator learns to rank.

    python bench/judged_samples.py --model geodexgrasp-shadow --data datasets/shadow-v1 \
        --splits train,val,test --n 256 --out datasets/shadow-v1-samples [--also-judge dexgraspbench]

For every object of the named splits of ``--data`` (in that order, objects sorted): ``--n``
grasps from ``--model`` on the object's dataset cloud (:class:`~equigrasp.data.dataset.ObjectClouds`,
the model's ``num_points``, seed 0), each shake-tested with the ``default`` preset (``labels/success``)
and every ``--also-judge`` preset (metric ``judge_<preset>``), written as one shard per object with
``penetration`` (m) per grasp. ``splits.json`` repeats ``--data``'s splits for these objects, so
the evaluator trains on the train objects' samples and is selected on val's; test is for the
benchmark only. The object's sampling generator is seeded from ``--seed`` and its id, so the
folder does not depend on the order or on an interruption: a rerun skips finished shards.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import torch


def main() -> int:
    from equigrasp.data.dataset import ObjectClouds, load_splits, save_splits
    from equigrasp.data.shards import Shard, finished_objects, load_index, shard_path, write_index, write_shard
    from equigrasp.data.synthesis.pipeline import judge_metrics
    from equigrasp.objects import load_object
    from equigrasp.pretrained import load
    from equigrasp.sim import judge_grasps

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default="geodexgrasp-shadow")
    parser.add_argument("--data", default="datasets/shadow-v1")
    parser.add_argument("--splits", default="train,val,test")
    parser.add_argument("--n", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--also-judge", default="dexgraspbench", help="comma-separated presets ('' for none)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)

    model = load(args.model)
    splits = load_splits(args.data)
    present = load_index(args.data)["objects"]
    names = [s for s in args.splits.split(",") if s]
    ordered = [(s, i) for s in names for i in sorted(splits[s]) if i in present]
    out = Path(args.out)
    (out / "shards").mkdir(parents=True, exist_ok=True)
    save_splits(out, {s: sorted(i for t, i in ordered if t == s) for s in names})
    also = tuple(p for p in args.also_judge.split(",") if p)
    clouds = ObjectClouds(None, model.config.num_points)
    done = finished_objects(out)
    info = {"model": args.model, "data": args.data, "n": args.n, "seed": args.seed, "judge": "default",
            "also_judge": list(also), "command": " ".join(sys.argv)}
    for k, (split, object_id) in enumerate(ordered):
        if object_id in done:
            continue
        start = time.perf_counter()
        points, normals = clouds.full(object_id)
        generator = torch.Generator().manual_seed(args.seed * 1_000_003 + zlib.crc32(object_id.encode()))
        grasps = model.sample(torch.cat([points, normals], dim=1), args.n, generator=generator)
        grasps = dataclasses.replace(grasps.to(torch.float32), object_id=object_id)
        obj = load_object(object_id)
        verdicts = judge_grasps(grasps, obj, "default", hand=model.hand, backend="serial")
        metrics = {"penetration": np.array([v.penetration for v in verdicts], dtype=np.float32)}
        extra, seconds = judge_metrics(grasps, obj, also, hand=model.hand)
        metrics |= extra
        success = np.array([v.success for v in verdicts])
        attrs = {"method": "model-samples", "model": args.model, "seed": args.seed, "judge": "default",
                 "also_judge": list(also), "seconds": time.perf_counter() - start,
                 "judge_passed": {p: int(v.sum()) for p, v in ((p, extra[f"judge_{p}"]) for p in also)}}
        write_shard(shard_path(out, object_id), Shard(grasps, success, tuple(v.reason for v in verdicts), metrics,
                                                      attrs))
        write_index(out, info)
        print(f"{split} {object_id}: {int(success.sum())}/{args.n} passed "
              + " ".join(f"{p} {attrs['judge_passed'][p]}" for p in also)
              + f" ({attrs['seconds']:.0f} s; {k + 1}/{len(ordered)})", file=sys.stderr, flush=True)
    write_index(out, info)
    return 0


if __name__ == "__main__":
    sys.exit(main())

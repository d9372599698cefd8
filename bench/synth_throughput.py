"""Validated grasps per second of `equigrasp synth`, for named synthesis presets, in one run.

    python bench/synth_throughput.py [--hand shadow] [--objects ID,ID,...] [--presets fast dexgraspnet]
                                     [--workers 2] [--out /tmp/synth_throughput]

A preset may carry overrides of its fields: ``fast:iterations=750,annealing_period=8``.

For each preset: the same objects, one round each (the preset's batch), every candidate judged
with the default preset; prints wall seconds, candidates, judge passes, validated grasps per
wall second over all workers, and the ratio of each preset's rate to the first one's. Results
for the same objects and seed are shards under OUT/<preset> (a rerun reuses them: delete OUT to
measure again).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from equigrasp.data.shards import read_shard
from equigrasp.data.synthesis.config import SynthesisConfig, synthesis_preset
from equigrasp.data.synthesis.runner import run_synthesis

DEFAULT_OBJECTS = "primitives/cylinder_r030_h120,household/mug,primitives/box_x050_y030_z120,household/apple"


def preset_with_overrides(spec: str) -> SynthesisConfig:
    """``NAME`` or ``NAME:field=value,field=value`` (values parsed as JSON numbers or strings)."""
    name, _, overrides = spec.partition(":")
    changes = {}
    for item in filter(None, overrides.split(",")):
        key, _, value = item.partition("=")
        try:
            changes[key] = json.loads(value)
        except json.JSONDecodeError:
            changes[key] = value
    return replace(synthesis_preset(name), **changes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--objects", default=DEFAULT_OBJECTS)
    parser.add_argument("--presets", nargs="+", default=["fast", "dexgraspnet"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="/tmp/synth_throughput")
    args = parser.parse_args()
    rows = []
    for name in args.presets:
        out = Path(args.out) / name.replace(":", "_").replace(",", "_").replace("=", "")
        start = time.perf_counter()
        index = run_synthesis(args.hand, args.objects, out, config=preset_with_overrides(name), workers=args.workers)
        wall = time.perf_counter() - start
        shards = [read_shard(out / entry["file"], validate=False) for entry in index["objects"].values()]
        candidates = sum(s.candidates for s in shards)
        passed = sum(int(s.success.sum()) for s in shards)
        core_seconds = sum(s.attrs["seconds"] for s in shards)
        pen = np.concatenate([s.metrics["penetration"][s.success] for s in shards])
        rows.append({"preset": name, "objects": len(shards), "candidates": candidates, "passed": passed,
                     "pass_rate": passed / candidates, "wall_s": wall, "core_s": core_seconds,
                     "passed_per_s_wall": passed / wall, "passed_per_core_s": passed / core_seconds,
                     "penetration_passed_mean_mm": 1000 * float(pen.mean()) if len(pen) else float("nan")})
    base = rows[0]["passed_per_core_s"]
    for row in rows:
        row["ratio_to_first"] = row["passed_per_core_s"] / base if base else float("nan")
        print(json.dumps(row))
    print("wall_s is this run's wall time (reruns reuse shards: delete --out to remeasure); "
          "passed_per_core_s uses each shard's own synthesis + judge seconds")


if __name__ == "__main__":
    main()

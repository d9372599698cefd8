"""Synthesis speed side by side: `quick` against the flywheel (or any presets) on the same objects.

    python bench/synth_speed.py [--presets quick flywheel] [--objects ID,ID,...]
                                [--flywheel-from datasets/shadow-v1] [--also-judge dexgraspbench]
                                [--out /tmp/synth_speed]

A preset may carry overrides of its fields (``flywheel:first_step=1200``, as in
bench/synth_throughput.py). Presets whose name starts with ``flywheel`` start from
``--flywheel-from``'s training grasps (`equigrasp synth --flywheel-from`); the others from the
random start. Each preset makes one round per object with every judge (one process, objects
outermost, presets in turn), in its own folder under OUT (a rerun reuses finished shards: delete
OUT to measure again).

Per preset: candidates synthesised and judged, passes under each judge, core seconds split into
synthesis / default judge / further judges, validated grasps per core-second and on two cores
(2 x per core-second: one process per core), and the diversity of the passing grasps (default
judge) per object, averaged over the objects where both presets have at least ``--min-passed``:
joint std, rotation diversity (``equigrasp.metrics.diversity``), the first PCA component's share,
``self_emd`` (the EMD, ``equigrasp.eval.distribution``, between two random halves of an
object's passes, at the same count for both presets: how far apart a preset's grasps lie) and
``emd_to_first`` (EMD from the preset's passes to the first preset's, same count, against the
first preset's own halves: whether the distribution moved).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from equigrasp.data.shards import read_shard, shard_path
from equigrasp.data.synthesis.runner import synthesise_object
from equigrasp.eval.distribution import earth_movers_distance
from equigrasp.metrics.diversity import diversity
from synth_throughput import preset_with_overrides

# three instances whose base object is a shadow-v1 training object (the "scale" rule) and five
# that draw on the nearest training objects; primitives, household and shapes, some scaled
DEFAULT_OBJECTS = ("household/mug@0.80,shapes/143@1.25,primitives/box_x050_y030_z120@1.25,"
                   "primitives/cylinder_r030_h120,household/apple,household/stapler,shapes/500,"
                   "primitives/sphere_r030@0.80")


def folder(args, spec: str) -> Path:
    return Path(args.out) / spec.replace(":", "_").replace(",", "_").replace("=", "")


def make_shards(args) -> None:
    """One round per object and preset, objects outermost (so a change of machine load hits every
    preset alike); a shard already in OUT is kept."""
    for object_id in args.objects.split(","):
        for spec in args.presets:
            out = folder(args, spec)
            if shard_path(out, object_id).is_file():
                continue
            library = args.flywheel_from if spec.startswith("flywheel") else None
            start = time.perf_counter()
            entry = synthesise_object(args.hand, object_id, str(out), preset_with_overrides(spec), 0, "default",
                                      also_judge=args.also_judge, flywheel_from=library)
            print(f"{spec} {object_id}: {entry['passed']}/{entry['candidates']} passed, "
                  f"{time.perf_counter() - start:.0f} s", flush=True)


def preset_row(spec: str, args) -> tuple[dict, dict]:
    """The sums over a preset's shards, and each object's passing grasps."""
    row = {"preset": spec, "synthesised": 0, "judged": 0, "passed": 0, "synth_s": 0.0, "judge_s": 0.0} | {
        f"passed_{p}": 0 for p in args.also_judge} | {f"{p}_s": 0.0 for p in args.also_judge}
    passes = {}
    for object_id in args.objects.split(","):
        shard = read_shard(shard_path(folder(args, spec), object_id), validate=False)
        a = shard.attrs
        row["synthesised"] += int(a.get("synthesised", a["candidates"]))
        row["judged"] += shard.candidates
        row["passed"] += int(shard.success.sum())
        row["synth_s"] += a["synth_seconds"]
        row["judge_s"] += a["judge_seconds"]
        for p in args.also_judge:
            row[f"passed_{p}"] += shard.judge_counts()[p]
            row[f"{p}_s"] += a["also_judge_seconds"][p]
        passes[object_id] = shard.grasp[np.flatnonzero(shard.success).tolist()]
    default_s = row["synth_s"] + row["judge_s"]
    all_s = default_s + sum(row[f"{p}_s"] for p in args.also_judge)
    row |= {"pass_rate_synthesised": row["passed"] / row["synthesised"],
            "pass_rate_judged": row["passed"] / max(row["judged"], 1),
            "passed_per_core_s_default": row["passed"] / default_s, "passed_per_core_s_all": row["passed"] / all_s,
            "per_s_2_cores_default": 2 * row["passed"] / default_s, "per_s_2_cores_all": 2 * row["passed"] / all_s}
    return row, passes


def halves(grasp, n: int, generator: torch.Generator):
    """Two disjoint random halves of ``n`` grasps each (needs 2n grasps)."""
    order = torch.randperm(len(grasp), generator=generator)
    return grasp[order[:n].tolist()], grasp[order[n:2 * n].tolist()]


def diversity_rows(passes: list[dict], presets: list[str], min_passed: int) -> list[dict]:
    """Per preset: means over the objects where every preset has >= min_passed passes."""
    objects = [o for o in passes[0] if all(len(p[o]) >= max(min_passed, 2) for p in passes)]
    rows = []
    for spec, mine in zip(presets, passes):
        figures = {"joint_std_rad": [], "rotation_diversity_deg": [], "pca_first": [], "self_emd": [],
                   "emd_to_first": [], "first_self_emd": []}
        for o in objects:
            d = diversity(mine[o])
            figures["joint_std_rad"].append(d["joint_std_rad"])
            figures["rotation_diversity_deg"].append(d["rotation_diversity_deg"])
            figures["pca_first"].append(d["pca_cumulative"][0])
            n = min(len(p[o]) for p in passes) // 2
            g = torch.Generator().manual_seed(0)
            a, b = halves(mine[o], n, g)
            figures["self_emd"].append(earth_movers_distance(a, b)["emd"])
            ref_a, ref_b = halves(passes[0][o], n, torch.Generator().manual_seed(1))
            figures["emd_to_first"].append(earth_movers_distance(a, ref_a)["emd"])
            figures["first_self_emd"].append(earth_movers_distance(ref_a, ref_b)["emd"])
        rows.append({"preset": spec, "objects": len(objects)} | {k: float(np.mean(v)) if v else math.nan
                                                                  for k, v in figures.items()})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--objects", default=DEFAULT_OBJECTS)
    parser.add_argument("--presets", nargs="+", default=["quick", "flywheel"])
    parser.add_argument("--flywheel-from", default="datasets/shadow-v1")
    parser.add_argument("--also-judge", default="dexgraspbench", help="comma-separated presets ('' for none)")
    parser.add_argument("--min-passed", type=int, default=8, help="objects with fewer passes are left out of diversity")
    parser.add_argument("--out", default="/tmp/synth_speed")
    args = parser.parse_args()
    args.also_judge = [p for p in args.also_judge.split(",") if p]
    make_shards(args)
    rows, passes = zip(*(preset_row(spec, args) for spec in args.presets))
    base = rows[0]["passed_per_core_s_default"]
    for row in rows:
        row["vs_first"] = row["passed_per_core_s_default"] / base if base else math.nan
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}))
    for row in diversity_rows(list(passes), list(args.presets), args.min_passed):
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}))
    print("per core-second: each shard's own synthesis + judge seconds (_default: the default judge only, "
          "_all: every judge); per_s_2_cores = 2 x per core-second")


if __name__ == "__main__":
    main()

"""The comparison table of issue 6: trained models, the oracle and the synthesiser, on a split's
objects (never trained on), judged by two presets.

    python bench/geodexgrasp_benchmark.py --data datasets/shadow-v1 --split test --n 64 \
        --model "GeoDexGrasp, DPM-Solver++ 10=runs/gdg/model:dpmsolver++:10" \
        --model "GeoDexGrasp, DDPM 100=runs/gdg/model:ddpm:100" \
        --model "coupled baseline=runs/coupled/model:dpmsolver++:10" \
        --model "GeoDexGrasp + 300 refinement steps=runs/gdg/model:dpmsolver++:10:300" \
        --oracle --synth-matched-to 0 --synth-iterations 300 --rotations 10 --out runs/table

Per row: success % under each preset, mean penetration (mm), joint std (rad) and rotation
diversity (deg) of the successful grasps and of all grasps, EMD to the split's reference
grasps, grasps/s at batch 256 (encoder included, one cloud), parameters.

* ``--synth-matched-to K`` adds the synthesiser with, per object, the wall time model K took
  for its n grasps.
* ``--rotations T`` adds, for each unrefined model (or those of ``--rotation-rows``), the
  success rate under T random rotations of every object (sampled on the rotated cloud, mapped
  back, judged on the object: equigrasp.eval.equivariance).
* A fourth field in a model spec refines its grasps with that many synthesis steps against the
  cloud (equigrasp.methods.refine); ``--synth-iterations K`` adds the synthesiser from its own
  initialisation for the same schedule's first K steps (on the mesh), so refinement and plain
  synthesis compare at equal steps.

Writes ``table.md`` and ``table.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch

import equigrasp
from equigrasp._io import atomic_write
from equigrasp.data.dataset import GraspDataset
from equigrasp.eval.equivariance import EquivarianceConfig, measure_equivariance
from equigrasp.eval.evaluate import EvalConfig, evaluate
from equigrasp.eval.shake import shake_judge
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand
from equigrasp.methods.base import OracleGenerator
from equigrasp.methods.geodexgrasp import GeoDexGrasp
from equigrasp.methods.refine import ANNEAL_CONFIG, REFINE_CONFIG, Refined
from equigrasp.methods.synthesis import SynthesisGenerator
from equigrasp.metrics.diversity import joint_std, rotation_diversity_deg
from equigrasp.objects import load_object


class WithSampler:
    """A GeoDexGrasp with a fixed solver (a GraspGenerator for the evaluation tools)."""

    def __init__(self, model: GeoDexGrasp, sampler: str, steps: int):
        self.model, self.sampler, self.steps = model, sampler, steps
        self.config = model.config

    def sample(self, cloud, n, *, generator=None):
        return self.model.sample(cloud, n, generator=generator, sampler=self.sampler, steps=self.steps)


def parse_model(spec: str):
    """``NAME=DIR[:sampler[:steps[:refine_steps]]]`` -> (name, generator, parameters, num_points)."""
    name, _, rest = spec.partition("=")
    path, sampler, steps, refine_steps = (rest.split(":") + ["", "", ""])[:4]
    model = equigrasp.load(path)  # GeoDexGrasp or the coupled baseline (the method registry says which)
    source = WithSampler(model, sampler or model.config.sampler, int(steps or model.config.sampler_steps))
    if refine_steps:
        source = Refined(source, dataclasses.replace(REFINE_CONFIG, iterations=int(refine_steps)))
    return name, source, sum(p.numel() for p in model.parameters()), model.config.num_points


def cloud_of(obj, points: int, seed: int) -> torch.Tensor:
    p, n = obj.sample_surface(points, generator=torch.Generator().manual_seed(seed))
    return torch.cat([p.float(), torch.nn.functional.normalize(n.float(), dim=-1)], dim=1)


def rate(source, cloud: torch.Tensor, batch: int = 256) -> float:
    source.sample(cloud, 8, generator=torch.Generator().manual_seed(0))  # warm-up
    start = time.perf_counter()
    source.sample(cloud, batch, generator=torch.Generator().manual_seed(0))
    return batch / (time.perf_counter() - start)


def judged(sets: dict[str, Grasp], references, presets, workers: int) -> dict:
    """Success under each preset; penetration, diversity of the successful grasps (the report's,
    per object then averaged) and EMD under the first; diversity of all grasps per object."""
    row = {"joint_std_all_rad": sum(joint_std(g.joints) for g in sets.values()) / len(sets),
           "rotation_diversity_all_deg": sum(rotation_diversity_deg(g.rotation) for g in sets.values()) / len(sets)}
    for k, preset in enumerate(presets):
        report = evaluate(sets, list(sets), judge=shake_judge(preset, workers=workers), n=None,
                          references=references if k == 0 else None, config=EvalConfig())
        row[f"success_{preset}"] = report.summary.get("success_rate")
        if k == 0:
            for key in ("penetration_mean_mm", "joint_std_rad", "rotation_diversity_deg", "emd"):
                row[key] = report.summary.get(key)
    return row


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="test")
    parser.add_argument("--n", type=int, default=64)
    parser.add_argument("--model", action="append", default=[], help="NAME=DIR[:sampler:steps]")
    parser.add_argument("--oracle", action="store_true")
    parser.add_argument("--synth-matched-to", type=int, default=None)
    parser.add_argument("--synth-iterations", type=int, default=None)
    parser.add_argument("--rotations", type=int, default=0)
    parser.add_argument("--rotation-rows", default=None,
                        help="comma-separated model indices for --rotations (default: every unrefined model)")
    parser.add_argument("--presets", default="default,dexgraspbench")
    parser.add_argument("--points", type=int, default=None, help="cloud points (default: each model's num_points)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    presets = args.presets.split(",")
    dataset = GraspDataset(args.data, args.split, num_points=16, passed_only=True)
    ids = sorted(dataset.grasps_per_object())
    counts = dataset.grasps_per_object()
    ids = [i for i in ids if counts[i] > 0]  # the oracle and EMD need the object's passed grasps
    references = {i: dataset.object_grasps(i) for i in ids}
    objects = {i: load_object(i) for i in ids}
    rows, seconds = [], []
    rotation_rows = None if args.rotation_rows is None else {int(k) for k in args.rotation_rows.split(",")}
    for index, spec in enumerate(args.model):
        name, source, parameters, num_points = parse_model(spec)
        points = args.points or num_points
        clouds = {i: cloud_of(objects[i], points, k) for k, i in enumerate(ids)}
        sets, per_object = {}, {}
        for k, i in enumerate(ids):
            start = time.perf_counter()
            sets[i] = source.sample(clouds[i], args.n, generator=torch.Generator().manual_seed(k))
            per_object[i] = time.perf_counter() - start
        seconds.append(per_object)
        row = {"method": name, **judged(sets, references, presets, args.workers),
               "grasps_per_s_256": rate(source, clouds[ids[0]]),
               "parameters": parameters}
        refined = isinstance(source, Refined)
        if args.rotations and (index in rotation_rows if rotation_rows is not None else not refined):
            judge = shake_judge(presets[0], workers=args.workers)
            before, after = [], []
            for k, i in enumerate(ids):
                result = measure_equivariance(source, clouds[i], args.n, EquivarianceConfig(
                    transforms=args.rotations, transform_seed=k, sample_seed=k), judge=judge, obj=objects[i])
                before.append(result["success_rate"])
                after.append(result["success_rate_transformed"])
            row["success_rotated"] = sum(after) / len(after)
            row["success_unrotated"] = sum(before) / len(before)
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.oracle:
        sets = {i: OracleGenerator(references[i]).sample(None, args.n, generator=torch.Generator().manual_seed(k))
                for k, i in enumerate(ids)}
        rows.append({"method": "oracle (the split's own grasps)", **judged(sets, references, presets, args.workers)})
        print(json.dumps(rows[-1]), flush=True)
    if args.synth_matched_to is not None:
        hand = get_hand(references[ids[0]].hand)
        budget = seconds[args.synth_matched_to]
        sets = {i: SynthesisGenerator(hand, objects[i], seconds=budget[i]).sample(
            None, args.n, generator=torch.Generator().manual_seed(k)) for k, i in enumerate(ids)}
        rows.append({"method": f"synthesiser, matched to row {args.synth_matched_to}'s time per object",
                     **judged(sets, references, presets, args.workers)})
        print(json.dumps(rows[-1]), flush=True)
    if args.synth_iterations is not None:
        hand = get_hand(references[ids[0]].hand)
        config = dataclasses.replace(ANNEAL_CONFIG, iterations=args.synth_iterations)
        sets = {i: SynthesisGenerator(hand, objects[i], config).sample(
            None, args.n, generator=torch.Generator().manual_seed(k)) for k, i in enumerate(ids)}
        rows.append({"method": f"synthesiser, {args.synth_iterations} steps from its own initialisation",
                     **judged(sets, references, presets, args.workers)})
        print(json.dumps(rows[-1]), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / "table.json", "w") as f:
        json.dump({"data": args.data, "split": args.split, "n": args.n, "objects": ids, "rows": rows}, f, indent=1)
    columns = ["method"] + [f"success_{p}" for p in presets] + [
        "penetration_mean_mm", "joint_std_rad", "rotation_diversity_deg", "joint_std_all_rad",
        "rotation_diversity_all_deg", "emd", "grasps_per_s_256", "parameters",
        "success_unrotated", "success_rotated"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        cells = [row.get(c) for c in columns]
        lines.append("| " + " | ".join(_fmt(c, v) for c, v in zip(columns, cells, strict=True)) + " |")
    with atomic_write(out / "table.md", "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


def _fmt(column: str, value) -> str:
    if value is None:
        return "-"
    if isinstance(value, str):
        return value
    if column.startswith("success"):
        return f"{100 * value:.1f} %"
    if column == "parameters":
        return f"{int(value):,}"
    return f"{value:.3g}"


if __name__ == "__main__":
    main()

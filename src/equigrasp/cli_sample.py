"""``equigrasp sample``: grasps for an object from a trained model (the shipped default by name).

    equigrasp sample --object primitives/cylinder_r030_h120 --num 64 --out grasps.h5 [--judge]

The object is a built-in id or a mesh file (metres); the model sees an oriented cloud of
``--points`` surface samples (default: the model's ``num_points``). ``--refine K`` runs K
synthesis steps on the sampled grasps against that cloud (:mod:`equigrasp.methods.refine`).
``--judge`` then runs the shake test and writes its report beside the file.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import time
from pathlib import Path

import torch

from equigrasp.errors import InvalidInputError, require

DEFAULT_MODEL = "geodexgrasp-shadow"


def sample_grasps(object_ref: str | None, model_ref: str = DEFAULT_MODEL, num: int = 64, *, seed: int = 0,
                  points: int | None = None, refine_steps: int = 0):
    """(grasps, object, seconds): ``num`` grasps of ``model_ref`` for the object (object frame),
    scored and best first (:func:`score_and_sort`); ``seconds`` is the sampling time alone."""
    from equigrasp.demo import resolve_object
    from equigrasp.methods.refine import REFINE_CONFIG, Refined
    from equigrasp.pretrained import load

    require(isinstance(num, int) and num >= 1, f"--num must be a positive integer, got {num!r}")
    require(refine_steps >= 0, f"--refine must be >= 0 steps, got {refine_steps}")
    obj = resolve_object(object_ref)
    model = load(model_ref)
    points = points or getattr(getattr(model, "config", None), "num_points", 2048)
    require(points >= 16, f"--points must be at least 16, got {points}")
    generator = torch.Generator().manual_seed(seed)
    p, n = obj.sample_surface(points, generator=generator)
    cloud = torch.cat([p.float(), torch.nn.functional.normalize(n.float(), dim=-1)], dim=1)
    source = model if refine_steps == 0 else Refined(
        model, dataclasses.replace(REFINE_CONFIG, iterations=refine_steps))
    start = time.perf_counter()
    grasps = source.sample(cloud, num, generator=generator)
    seconds = time.perf_counter() - start
    return score_and_sort(dataclasses.replace(grasps, object_id=obj.name), cloud, generator), obj, seconds


def score_and_sort(grasps, cloud: torch.Tensor, generator: torch.Generator):
    """``grasps`` with ``scores`` (:func:`~equigrasp.methods.refine.energy_scores` against the
    cloud, unless the method gave its own), best first."""
    from equigrasp.hands import get_hand
    from equigrasp.methods.refine import energy_scores

    if grasps.scores is None:
        grasps = dataclasses.replace(grasps, scores=energy_scores(grasps, cloud, get_hand(grasps.hand),
                                                                   generator=generator))
    return grasps[torch.argsort(grasps.scores, descending=True, stable=True)]


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix not in (".h5", ".hdf5"):
        raise InvalidInputError(f"--out must be an HDF5 grasp file ending in .h5, got {out}")
    grasps, obj, seconds = sample_grasps(args.object, args.model, args.num, seed=args.seed, points=args.points,
                                         refine_steps=args.refine)
    out.parent.mkdir(parents=True, exist_ok=True)
    grasps.save(out)
    summary = {"object": obj.name, "hand": grasps.hand, "model": args.model, "grasps": len(grasps),
               "seconds": round(seconds, 3), "grasps_per_second": round(len(grasps) / seconds, 1), "file": str(out)}
    if args.judge:
        from equigrasp.eval.cli import run_eval_command

        report_dir = out.with_name(out.stem + "_report")
        object_ref = args.object if args.object and Path(args.object).exists() else obj.name  # a mesh file as given
        run_eval_command(out, object_ref, preset=args.preset, out_dir=report_dir, stdout=io.StringIO())
        report = json.loads((report_dir / "report.json").read_text())["summary"]
        summary |= {"success_rate": report.get("success_rate"), "penetration_mean_mm": report.get("penetration_mean_mm"),
                    "report": str(report_dir)}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{summary['grasps']} {summary['hand']} grasps for {summary['object']} from {summary['model']} "
              f"in {summary['seconds']:.2f} s ({summary['grasps_per_second']:.0f} grasps/s) -> {out}")
        if args.judge:
            print(f"judge ({args.preset}): success {100 * summary['success_rate']:.1f} %, mean penetration "
                  f"{summary['penetration_mean_mm']:.1f} mm; report in {summary['report']}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("sample", help="generate grasps for an object with a trained model")
    p.add_argument("--object", default=None, help="object id or mesh file in metres (default: the demo's cylinder)")
    p.add_argument("--model", default=DEFAULT_MODEL, help=f"shipped model name or saved folder ({DEFAULT_MODEL})")
    p.add_argument("--num", type=int, default=64, help="grasps (64)")
    p.add_argument("--out", default="grasps.h5", help="grasp file to write (grasps.h5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cloud and the sampler (0)")
    p.add_argument("--points", type=int, default=None, help="cloud points (default: the model's)")
    p.add_argument("--refine", type=int, default=0, help="synthesis steps on the grasps against the cloud (0)")
    p.add_argument("--judge", action="store_true", help="run the shake test and write its report")
    p.add_argument("--preset", default="default", help="shake-test preset for --judge: default, dexgraspbench")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
    p.set_defaults(run=run)

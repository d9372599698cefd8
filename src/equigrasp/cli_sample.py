"""``equigrasp sample``: grasps for an object from a trained model (the shipped default by name).

    equigrasp sample --object primitives/cylinder_r030_h120 --num 64 --out grasps.h5 [--judge]

The object is a built-in id, a mesh, a point cloud or a depth image with its intrinsics
(:mod:`equigrasp.objects.inputs`); the model sees an oriented cloud of ``--points`` points
(default: the model's ``num_points``) and the grasps come back in the input's frame, scored and
best first. ``--rank`` picks the score: ``evaluator`` (the shared grasp evaluator's probability
of passing the judge, :mod:`equigrasp.models.evaluator`), ``energy`` (minus the synthesis energy
against the cloud) or ``none`` (the model's order); ``auto``, the default, is the evaluator where
one is shipped for the hand, else the energy. ``--refine K`` polishes the sampled grasps with K
steps of the synthesis energy against that cloud (:mod:`equigrasp.methods.refine`: small steps
that never make a grasp worse).
``--judge`` then runs the shake test (meshes only) and writes its report beside the file.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch

from equigrasp.errors import InvalidInputError, require

DEFAULT_MODEL = "geodexgrasp-shadow"
MAX_NUM = 100_000
RANKINGS = ("auto", "evaluator", "energy", "none")


def sample_grasps(object_ref: str | None, model_ref: str | None = DEFAULT_MODEL, num: int = 64, *, seed: int = 0,
                  points: int | None = None, refine_steps: int = 0, units: str = "auto",
                  intrinsics: str | None = None, mask: str | None = None, hand: str | None = None,
                  method: str = "geodexgrasp", rank: str = "auto", evaluator: str | None = None):
    """(grasps, object input, seconds): ``num`` grasps for the object (its frame), scored and best
    first (:func:`score_and_sort` with ``rank`` and ``evaluator``); ``seconds`` is the sampling
    time alone.

    ``object_ref`` is anything :func:`~equigrasp.objects.inputs.load_input` reads (an id, a mesh,
    a cloud, a depth image with ``intrinsics``); ``model_ref`` None picks the shipped model of
    ``method`` for ``hand`` (default shadow); a ``hand`` the model is not for is refused."""
    from equigrasp.demo import default_model
    from equigrasp.objects.inputs import load_input
    from equigrasp.pretrained import load

    require(isinstance(num, int) and num >= 1, f"--num must be a positive integer, got {num!r}")
    require(num <= MAX_NUM, f"--num is at most {MAX_NUM:,} per call, got {num:,}; call again with other seeds")
    require(refine_steps >= 0, f"--refine must be >= 0 steps, got {refine_steps}")
    check_rank(rank, evaluator)
    model_ref = model_ref or default_model(method, hand or "shadow")
    model = load(model_ref)
    model_hand = getattr(getattr(model, "config", None), "hand", None)
    require(hand is None or model_hand in (None, hand),
            f"model {model_ref} makes {model_hand} grasps, not {hand}; drop --hand or pick a {hand} model")
    generator = torch.Generator().manual_seed(seed)
    given = load_input(object_ref, points=points or model_points(model), generator=generator, units=units,
                       intrinsics=intrinsics, mask=mask)
    grasps, seconds = sample_for(model, given, num, generator, refine_steps=refine_steps, rank=rank,
                                 evaluator=evaluator)
    return grasps, given, seconds


def check_rank(rank: str, evaluator: str | None = None) -> None:
    """A clear error for an unknown ``rank``, or an ``evaluator`` given with another ranking."""
    require(rank in RANKINGS, f"--rank must be one of {', '.join(RANKINGS)}, got {rank!r}")
    require(evaluator is None or rank in ("auto", "evaluator"),
            f"--evaluator is used only by --rank evaluator (or auto), not --rank {rank}")


def model_points(model) -> int:
    """The cloud size a model was trained on (2048 when it does not say)."""
    return int(getattr(getattr(model, "config", None), "num_points", 2048))


def sample_for(model, given, num: int, generator: torch.Generator, *, refine_steps: int = 0, rank: str = "auto",
               evaluator: str | None = None):
    """(grasps, seconds): ``num`` grasps of ``model`` for an :class:`~equigrasp.objects.inputs.ObjectInput`,
    optionally refined, scored and best first (``rank``, ``evaluator``: :func:`score_and_sort`);
    ``seconds`` is the sampling time alone."""
    from equigrasp.methods.refine import REFINE_CONFIG, Refined

    source = model if refine_steps == 0 else Refined(model, dataclasses.replace(REFINE_CONFIG, iterations=refine_steps))
    start = time.perf_counter()
    grasps = source.sample(given.cloud, num, generator=generator)
    seconds = time.perf_counter() - start
    grasps = dataclasses.replace(grasps, object_id=given.name)
    return score_and_sort(grasps, given.cloud, generator, rank=rank, evaluator=evaluator), seconds


def score_and_sort(grasps, cloud: torch.Tensor, generator: torch.Generator, *, rank: str = "auto",
                   evaluator: str | None = None):
    """``grasps`` with ``scores``, best first.

    ``rank``: ``"evaluator"`` (probability of passing from ``evaluator``, a saved evaluator folder
    or shipped name, default the shipped ``evaluator-<hand>``), ``"energy"``
    (:func:`~equigrasp.methods.refine.energy_scores` against the cloud), ``"none"`` (the model's
    order, scores only if the method gave its own) or ``"auto"`` (a method's own scores; else the
    evaluator if one is given or shipped for the hand; else the energy)."""
    from equigrasp.hands import get_hand
    from equigrasp.methods.refine import energy_scores
    from equigrasp.pretrained import shipped_evaluator

    check_rank(rank, evaluator)
    if rank == "none":
        return grasps
    if rank == "auto":
        if grasps.scores is not None:
            return grasps[torch.argsort(grasps.scores, descending=True, stable=True)]
        rank = "evaluator" if evaluator is not None or shipped_evaluator(grasps.hand) else "energy"
    if rank == "evaluator":
        name = evaluator or shipped_evaluator(grasps.hand)
        require(name is not None, f"no evaluator is shipped for {grasps.hand}; give one with --evaluator DIR "
                                  "(train it with `equigrasp train evaluator`) or use --rank energy")
        scores = _evaluator(name).score(cloud, grasps, generator=generator)
    else:
        scores = energy_scores(grasps, cloud, get_hand(grasps.hand), generator=generator)
    grasps = dataclasses.replace(grasps, scores=scores.to(grasps.translation.dtype))
    return grasps[torch.argsort(grasps.scores, descending=True, stable=True)]


_EVALUATORS: dict[str, object] = {}


def _evaluator(name: str):
    """The evaluator ``name`` (shipped name or folder), loaded once per process."""
    from equigrasp.pretrained import load_evaluator

    if name not in _EVALUATORS:
        _EVALUATORS[name] = load_evaluator(name)
    return _EVALUATORS[name]


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix not in (".h5", ".hdf5"):
        raise InvalidInputError(f"--out must be an HDF5 grasp file ending in .h5, got {out}")
    grasps, given, seconds = sample_grasps(
        args.object, args.model, args.num, seed=args.seed, points=args.points, refine_steps=args.refine,
        units=args.units, intrinsics=args.intrinsics, mask=args.mask, hand=args.hand, method=args.method,
        rank=args.rank, evaluator=args.evaluator)
    if args.judge and given.object is None:
        raise InvalidInputError(f"--judge simulates the object, which needs its mesh; {args.object} is a {given.kind} "
                                "(sample without --judge, or give the mesh)")
    out.parent.mkdir(parents=True, exist_ok=True)
    grasps.save(out)
    model = args.model or f"{args.method}-{grasps.hand}"
    summary = {"object": given.name, "input": given.kind, "hand": grasps.hand, "model": model, "grasps": len(grasps),
               "seconds": round(seconds, 3), "grasps_per_second": round(len(grasps) / seconds, 1), "file": str(out),
               "notes": list(given.notes)}
    if args.judge:
        from equigrasp.eval.cli import judge_grasps

        report_dir = out.with_name(out.stem + "_report")
        report = judge_grasps(grasps, given.object, preset=args.preset, method=out.name,
                              settings={"grasps_file": str(out), "model": model})
        report.write(report_dir)
        summary |= {"success_rate": report.summary.get("success_rate"),
                    "penetration_mean_mm": report.summary.get("penetration_mean_mm"), "report": str(report_dir)}
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    for note in given.notes:
        print(note)
    print(f"{summary['grasps']} {summary['hand']} grasps for {summary['object']} from {model} "
          f"in {summary['seconds']:.2f} s ({summary['grasps_per_second']:.0f} grasps/s), best score first -> {out}")
    if args.judge:
        print(f"judge ({args.preset}): success {100 * summary['success_rate']:.1f} %, mean penetration "
              f"{summary['penetration_mean_mm']:.1f} mm; report in {summary['report']}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("sample", help="generate grasps for an object with a trained model")
    p.add_argument("--object", default=None,
                   help="object id, mesh (obj stl ply glb), point cloud (ply npy npz pcd) or depth image (png npy "
                        "with --intrinsics); default: the demo's cylinder")
    p.add_argument("--hand", default=None, help="hand (default: the model's; shadow for the shipped model)")
    p.add_argument("--method", default="geodexgrasp", help="method whose shipped model to use (geodexgrasp)")
    p.add_argument("--model", default=None, help="model name or saved folder (default: the shipped <method>-<hand>)")
    p.add_argument("--units", default="auto", help="units of a file: auto (over 2 m across reads as mm), m, cm, mm")
    p.add_argument("--intrinsics", default=None, help="camera intrinsics JSON for a depth image (fx fy cx cy)")
    p.add_argument("--mask", default=None, help="object mask for a depth image (non-zero pixels are the object)")
    p.add_argument("--num", type=int, default=64, help="grasps (64)")
    p.add_argument("--out", default="grasps.h5", help="grasp file to write (grasps.h5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cloud and the sampler (0)")
    p.add_argument("--points", type=int, default=None, help="cloud points (default: the model's)")
    p.add_argument("--refine", type=int, default=0, help="polish steps of the synthesis energy on the grasps against the cloud (0; 100 is plenty)")
    p.add_argument("--rank", default="auto", choices=RANKINGS,
                   help="what orders the grasps: evaluator (probability of passing), energy (synthesis energy on "
                        "the cloud), none (the model's order), auto (the evaluator where one is shipped for the "
                        "hand, else energy) (auto)")
    p.add_argument("--evaluator", default=None, help="grasp evaluator folder or shipped name for --rank evaluator "
                                                     "(default: the shipped evaluator-<hand>)")
    p.add_argument("--judge", action="store_true", help="run the shake test and write its report")
    p.add_argument("--preset", default="default", help="shake-test preset for --judge: default, dexgraspbench")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
    p.set_defaults(run=run)

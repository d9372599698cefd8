"""The use cases, above every layer: resolve an input, sample, rank, refine, judge, report.

The CLI adapters (:mod:`equigrasp.cli`), the HTTP service (:mod:`equigrasp.service`) and the
demo (:mod:`equigrasp.demo`) all call these functions; none of them does product work itself.

>>> from equigrasp import api
>>> grasps, given, seconds = api.sample_grasps("primitives/cylinder_r030_h120", num=16, seed=0)
>>> report = api.judge(grasps, given.object)

- :func:`sample_grasps`: an object reference (id, mesh, cloud, depth image) and a model
  reference (shipped name, folder, or the shipped model of a method and hand) -> grasps in the
  input's frame, best first;
- :func:`sample_for`: the same from a loaded model and a resolved input (the service's path);
- :func:`score_and_sort`: rank grasps by the shared grasp evaluator, the synthesis energy, or
  the method's own order (:data:`RANKINGS`);
- :func:`judge`: every metric of one object's grasps with a judge of the registry
  (:mod:`equigrasp.eval.judges`: ``shake``, ``lift``), as a :class:`~equigrasp.eval.Report`;
- :func:`evaluate_file`: judge a grasp file and write its report (``equigrasp eval``);
- :func:`export_file`: a grasp file in DexGraspBench's format (``equigrasp export``).
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

import torch

from equigrasp.errors import InvalidInputError, require

MAX_NUM = 100_000
RANKINGS = ("auto", "evaluator+energy", "evaluator", "energy", "none")
# weight of the standardised energy beside the standardised evaluator logit in "evaluator+energy",
# chosen on shadow-v1's val objects (BENCHMARKS.md, "The grasp evaluator": 0.5 over 1.0)
ENERGY_WEIGHT = 0.5


# --------------------------------------------------------------------------- sample
def sample_grasps(object_ref: str | None, model_ref: str | None = None, num: int = 64, *, seed: int = 0,
                  points: int | None = None, refine_steps: int = 0, units: str = "auto",
                  intrinsics: str | None = None, mask: str | None = None, hand: str | None = None,
                  method: str | None = None, rank: str = "auto", evaluator: str | None = None,
                  candidates: int | None = None):
    """(grasps, object input, seconds): ``num`` grasps for the object (its frame), scored and best
    first (:func:`score_and_sort` with ``rank`` and ``evaluator``; with ``candidates``, the best
    ``num`` of that many: :func:`sample_for`); ``seconds`` is the sampling time alone.

    ``object_ref`` is anything :func:`~equigrasp.objects.inputs.load_input` reads (an id, a mesh,
    a cloud, a depth image with ``intrinsics``); ``model_ref`` None picks the shipped model of
    ``method`` (default :data:`~equigrasp.pretrained.DEFAULT_METHOD`) for ``hand`` (default shadow);
    a ``hand`` the model is not for is refused."""
    from equigrasp.objects.inputs import check_points, load_input
    from equigrasp.pretrained import default_model, load

    require(isinstance(num, int) and num >= 1, f"--num must be a positive integer, got {num!r}")
    require(num <= MAX_NUM, f"--num is at most {MAX_NUM:,} per call, got {num:,}; call again with other seeds")
    require(refine_steps >= 0, f"--refine must be >= 0 steps, got {refine_steps}")
    check_candidates(candidates, num, rank)
    check_rank(rank, evaluator)
    if points is not None:
        check_points(points)
    model_ref = model_ref or default_model(method, hand)
    model = load(model_ref)
    check_hand(model, hand, model_ref)
    points = check_points(model_points(model) if points is None else points, model_min_points(model))
    generator = torch.Generator().manual_seed(seed)
    given = load_input(object_ref, points=points, generator=generator, units=units,
                       intrinsics=intrinsics, mask=mask)
    grasps, seconds = sample_for(model, given, num, generator, refine_steps=refine_steps, rank=rank,
                                 evaluator=evaluator, candidates=candidates)
    return grasps, given, seconds


def check_candidates(candidates: int | None, num: int, rank: str) -> None:
    """A clear error unless ``candidates`` is None or a count in [num, MAX_NUM] with a ranking."""
    if candidates is None:
        return
    require(isinstance(candidates, int) and not isinstance(candidates, bool) and num <= candidates <= MAX_NUM,
            f"--candidates must be an integer from --num ({num}) to {MAX_NUM:,}, got {candidates!r}")
    require(rank != "none", "--candidates keeps the best-ranked grasps; it needs a ranking, not --rank none")


def check_hand(model, hand: str | None, name) -> None:
    """A clear error when ``hand`` is given and ``model`` makes another hand's grasps."""
    model_hand = model_hand_name(model)
    require(hand is None or model_hand in (None, hand),
            f"model {name} makes {model_hand} grasps, not {hand}; drop --hand or pick a {hand} model")


def model_hand_name(model) -> str | None:
    """The hand a loaded model makes grasps for (None when it does not say)."""
    return getattr(getattr(model, "config", None), "hand", None)


def model_points(model) -> int:
    """The cloud size a model was trained on (2048 when it does not say)."""
    return int(getattr(getattr(model, "config", None), "num_points", 2048))


def model_min_points(model) -> int:
    """The fewest cloud points ``model`` samples from: its own ``min_points`` where it says, else
    what its config's SIM(3) encoder and point-token denoiser need (16 at least)."""
    from equigrasp.objects.inputs import MIN_SAMPLE_POINTS

    own = getattr(model, "min_points", None)
    if own is not None:
        return max(int(own), MIN_SAMPLE_POINTS)
    config = getattr(model, "config", None)
    need = [MIN_SAMPLE_POINTS, getattr(getattr(config, "encoder", None), "min_points", 0)]
    tokens = getattr(config, "denoiser_config", None) if getattr(config, "stage3", None) == "vn" else None
    if tokens is not None:  # the point-token denoiser: k neighbours around each of num_tokens centres
        need += [tokens.num_tokens, tokens.k]
    return max(need)


def sample_for(model, given, num: int, generator: torch.Generator, *, refine_steps: int = 0, rank: str = "auto",
               evaluator: str | None = None, candidates: int | None = None):
    """(grasps, seconds): ``num`` grasps of ``model`` for an :class:`~equigrasp.objects.inputs.ObjectInput`,
    optionally refined (``refine_steps`` of :mod:`equigrasp.methods.refine`), scored and best first
    (``rank``, ``evaluator``: :func:`score_and_sort`); ``seconds`` is the sampling time alone.

    With ``candidates``: draw that many, rank them, keep the best ``num``, and only then refine
    those (they keep their rank and score): ranking first and polishing only the kept grasps
    is what measures best (BENCHMARKS.md, "The grasp evaluator") and costs ``num`` polishes,
    not ``candidates``."""
    from equigrasp.methods.refine import REFINE_CONFIG, Refined, refine

    check_candidates(candidates, num, rank)
    if candidates is not None:
        start = time.perf_counter()
        grasps = model.sample(given.cloud, candidates, generator=generator)
        seconds = time.perf_counter() - start
        grasps = dataclasses.replace(grasps, object_id=given.name)
        kept = score_and_sort(grasps, given.cloud, generator, rank=rank, evaluator=evaluator)[:num]
        if refine_steps:
            polished = refine(kept, given.cloud, _hand_of(kept),
                              dataclasses.replace(REFINE_CONFIG, iterations=refine_steps), generator=generator)
            kept = dataclasses.replace(polished, scores=kept.scores, object_id=given.name)
        return kept, seconds
    source = model if refine_steps == 0 else Refined(model, dataclasses.replace(REFINE_CONFIG, iterations=refine_steps))
    start = time.perf_counter()
    grasps = source.sample(given.cloud, num, generator=generator)
    seconds = time.perf_counter() - start
    grasps = dataclasses.replace(grasps, object_id=given.name)
    return score_and_sort(grasps, given.cloud, generator, rank=rank, evaluator=evaluator), seconds


def _hand_of(grasps):
    from equigrasp.hands import get_hand

    return get_hand(grasps.hand)


# --------------------------------------------------------------------------- rank
def check_rank(rank: str, evaluator: str | None = None) -> None:
    """A clear error for an unknown ``rank``, or an ``evaluator`` given with another ranking."""
    require(rank in RANKINGS, f"--rank must be one of {', '.join(RANKINGS)}, got {rank!r}")
    require(evaluator is None or rank in ("auto", "evaluator", "evaluator+energy"),
            f"--evaluator is used only by --rank evaluator, evaluator+energy or auto, not --rank {rank}")


def score_and_sort(grasps, cloud: torch.Tensor, generator: torch.Generator, *, rank: str = "auto",
                   evaluator: str | None = None):
    """``grasps`` with ``scores``, best first.

    ``rank``: ``"evaluator"`` (probability of passing from ``evaluator``, a saved evaluator folder
    or shipped name, default the shipped ``evaluator-<hand>``), ``"energy"``
    (:func:`~equigrasp.methods.refine.energy_scores` against the cloud), ``"evaluator+energy"``
    (:func:`combined_scores` of the two: the evaluator prefers deep grasps, the energy does not),
    ``"none"`` (the model's order, scores only if the method gave its own) or ``"auto"`` (a
    method's own scores; else evaluator+energy if an evaluator is given or shipped for the hand;
    else the energy)."""
    from equigrasp.hands import get_hand
    from equigrasp.methods.refine import energy_scores
    from equigrasp.pretrained import shipped_evaluator

    check_rank(rank, evaluator)
    if rank == "none":
        return grasps
    if rank == "auto":
        if grasps.scores is not None:
            return grasps[torch.argsort(grasps.scores, descending=True, stable=True)]
        rank = "evaluator+energy" if evaluator is not None or shipped_evaluator(grasps.hand) else "energy"
    if rank in ("evaluator", "evaluator+energy"):
        name = evaluator or shipped_evaluator(grasps.hand)
        require(name is not None, f"no evaluator is shipped for {grasps.hand}; give one with --evaluator DIR "
                                  "(train it with `equigrasp train evaluator`) or use --rank energy")
        scores = _evaluator(name).score(cloud, grasps, generator=generator)
        if rank == "evaluator+energy":
            scores = combined_scores(scores, energy_scores(grasps, cloud, get_hand(grasps.hand), generator=generator))
    else:
        scores = energy_scores(grasps, cloud, get_hand(grasps.hand), generator=generator)
    grasps = dataclasses.replace(grasps, scores=scores.to(grasps.translation.dtype))
    return grasps[torch.argsort(grasps.scores, descending=True, stable=True)]


def combined_scores(probability: torch.Tensor, energy: torch.Tensor, weight: float = ENERGY_WEIGHT) -> torch.Tensor:
    """``z(logit(probability)) + weight * z(energy)``, each standardised over the batch (one
    object's grasps): the evaluator's preference, tempered by the synthesis energy's (higher is
    better for both). A batch of one scores 0."""
    def z(x: torch.Tensor) -> torch.Tensor:
        x = x.double()
        return (x - x.mean()) / x.std(unbiased=False).clamp_min(1e-12)

    p = probability.double().clamp(1e-6, 1 - 1e-6)
    return z(torch.log(p) - torch.log1p(-p)) + weight * z(energy)


_EVALUATORS: dict[str, object] = {}


def _evaluator(name: str):
    """The evaluator ``name`` (shipped name or folder), loaded once per process."""
    from equigrasp.pretrained import load_evaluator

    if name not in _EVALUATORS:
        _EVALUATORS[name] = load_evaluator(name)
    return _EVALUATORS[name]


# --------------------------------------------------------------------------- judge and report
def judge(grasps, obj, *, preset: str = "default", by: str = "shake", method: str | None = None,
          settings: dict | None = None, progress: bool | None = None):
    """Every metric of one object's grasps as a :class:`~equigrasp.eval.Report`, judged by the
    judge ``by`` of the registry (:func:`~equigrasp.eval.judges.get_judge`) with its ``preset``;
    the force metrics use the judge's friction and object mass. ``obj`` is an object id, a mesh
    path or an ObjectModel; ``progress`` None prints per-grasp progress for more than one grasp."""
    from equigrasp.eval.evaluate import EvalConfig, evaluate
    from equigrasp.eval.judges import get_judge

    chosen = get_judge(by, preset, progress=len(grasps) > 1 if progress is None else progress)
    return evaluate(grasps, [obj], judge=chosen, n=None, config=EvalConfig(**chosen.physics, progress=False),
                    method=method, settings={"preset": chosen.preset, **(settings or {})})


def evaluate_file(grasps_path: str | os.PathLike, object_ref: str | None = None, *, preset: str = "default",
                  by: str = "shake", out_dir: str | os.PathLike | None = None, units: str = "auto"):
    """(report, files written): judge a grasp file on one object (None: the file's ``object_id``;
    a mesh file is read in ``units`` as :func:`sample_grasps` reads it:
    :func:`~equigrasp.objects.inputs.file_object`) and write ``report.json``, ``report.md`` and
    the plots into ``out_dir`` (default ``eval_<file stem>``)."""
    from equigrasp.grasp import Grasp
    from equigrasp.objects.inputs import resolve_object

    grasps = Grasp.load(grasps_path)
    obj = resolve_object(_object_of(grasps, object_ref, grasps_path), units)
    report = judge(grasps, obj, preset=preset, by=by, method=Path(grasps_path).name,
                   settings={"grasps_file": str(grasps_path)})
    written = report.write(out_dir if out_dir is not None else default_report_dir(grasps_path))
    return report, written


def default_report_dir(grasps_path: str | os.PathLike) -> Path:
    """``eval_<grasp file stem>`` in the working directory."""
    return Path(f"eval_{Path(grasps_path).stem}")


def export_file(grasps_path: str | os.PathLike, out: str | os.PathLike, *, object_ref: str | None = None,
                preset: str = "dexgraspbench", units: str = "auto"):
    """A grasp file as DexGraspBench grasp files under ``out`` (:func:`~equigrasp.sim.export.export_dexgraspbench`);
    ``preset``'s pregrasp / squeeze rule fills grasps without their own; a mesh file is read in
    ``units`` (:func:`~equigrasp.objects.inputs.file_object`)."""
    from equigrasp.grasp import Grasp
    from equigrasp.objects.inputs import resolve_object
    from equigrasp.sim.export import export_dexgraspbench

    grasps = Grasp.load(grasps_path)
    obj = resolve_object(_object_of(grasps, object_ref, grasps_path), units)
    return export_dexgraspbench(grasps, obj, out, config=preset)


def _object_of(grasps, object_ref, grasps_path):
    object_ref = object_ref if object_ref is not None else grasps.object_id
    if object_ref is None:
        raise InvalidInputError(f"{grasps_path} names no object (no object_id attribute); pass --object ID|PATH")
    return object_ref

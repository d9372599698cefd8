"""`evaluate`: run any grasp generator (or given grasp sets) over objects and measure everything.

>>> report = evaluate(generator, ["primitives/cylinder_r030_h120"], judge=my_judge, n=100)
>>> report.write("eval_out")
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import torch

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.metrics.contact import (
    CONTACT_THRESHOLD_M,
    contact_counts,
    contact_summary,
    penetration_depth,
)
from equigrasp.eval.distribution import PoseDistance, coverage, earth_movers_distance
from equigrasp.metrics.diversity import diversity, pca_explained_variance, pose_features
from equigrasp.metrics.forces import force_metrics
from equigrasp.eval.judge import as_outcome, merge_outcomes, success_rates
from equigrasp.progress import Progress
from equigrasp.eval.report import ObjectResult, Report
from equigrasp.grasp import Grasp
from equigrasp.methods.base import OracleGenerator, check_cloud


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Settings of an evaluation (all written into the report).

    Attributes:
        cloud_points: points sampled on each object's surface for the generator.
        cloud_normals: hand the generator (N, 6) points + normals instead of (N, 3).
        contact_threshold: m, distance under which a contact candidate counts as touching.
        friction: Coulomb coefficient of Q1's cones and of the friction-violation rate.
        object_density, object_mass: the object's mass for the wrench residual's gravity
            (kg / m^3 times its volume, or kg when given); the default shake preset's values.
        distance: pose distance and coverage threshold (for references).
        progress: print progress to stderr (None: when there is more than one object).
    """

    cloud_points: int = 2048
    cloud_normals: bool = False
    contact_threshold: float = CONTACT_THRESHOLD_M
    friction: float = 0.6
    object_density: float = 400.0
    object_mass: float | None = None
    distance: PoseDistance = dataclasses.field(default_factory=PoseDistance)
    progress: bool | None = None

    def __post_init__(self) -> None:
        require_int(self.cloud_points, "cloud_points")
        require(self.contact_threshold > 0, "contact_threshold must be > 0 (metres)")
        require(self.friction > 0, "friction must be > 0")
        require(self.object_density > 0, "object_density must be > 0 (kg / m^3)")
        require(self.object_mass is None or self.object_mass > 0, "object_mass must be > 0 or None")


def resolve_objects(objects: Iterable[Any]) -> list[tuple[Any, torch.Tensor | None]]:
    """(object model, cloud or None) per entry: an id of a built-in set, a mesh path, an
    ObjectModel, or an (ObjectModel, cloud) pair."""
    from equigrasp.objects import ObjectModel
    from equigrasp.objects.inputs import resolve_object

    resolved = []
    for entry in objects:
        if isinstance(entry, tuple):
            require(len(entry) == 2 and isinstance(entry[0], ObjectModel),
                    "an object entry given as a tuple must be (ObjectModel, cloud)")
            resolved.append((entry[0], check_cloud(entry[1], f"cloud of {entry[0].name}")))
        elif isinstance(entry, ObjectModel):
            resolved.append((entry, None))
        elif isinstance(entry, str):
            resolved.append((resolve_object(entry), None))
        else:
            raise InvalidInputError(f"cannot evaluate on {entry!r}: give object ids, mesh paths, "
                                    "ObjectModels or (ObjectModel, cloud) pairs")
    require(len(resolved) > 0, "evaluate needs at least one object")
    return resolved


def _cloud(obj, config: EvalConfig, generator: torch.Generator) -> torch.Tensor:
    points, normals = obj.sample_surface(config.cloud_points, generator=generator)
    return torch.cat([points, normals], dim=1) if config.cloud_normals else points


def _grasps_for(source, obj, cloud, n, generator) -> tuple[Grasp, float | None]:
    """The grasps to judge on ``obj`` and the sampling time per grasp (None for given sets)."""
    if isinstance(source, (Grasp, Mapping)):
        if isinstance(source, Grasp):
            grasps = source
        elif obj.name in source:
            grasps = source[obj.name]
        else:
            raise InvalidInputError(f"no grasps given for object {obj.name!r}; "
                                    f"grasp sets are for {sorted(source)}")
        if n is not None:
            grasps = OracleGenerator(grasps).sample(None, n, generator=generator)
        return grasps, None
    require(n is not None and n >= 1, "evaluating a GraspGenerator needs n >= 1 grasps per object")
    start = time.perf_counter()
    grasps = source.sample(cloud, n, generator=generator)
    elapsed = time.perf_counter() - start
    require(isinstance(grasps, Grasp), f"{type(source).__name__}.sample returned "
                                       f"{type(grasps).__name__}, not a Grasp")
    return grasps, elapsed / max(len(grasps), 1)


def evaluate_object(obj, grasps: Grasp, hand, *, judge=None, reference: Grasp | None = None,
                    config: EvalConfig = EvalConfig()) -> tuple[ObjectResult, Any]:
    """Every metric of ``grasps`` (B) on ``obj``; returns the result and the judge's outcome.

    Diversity and coverage are of the successful grasps (all grasps without a judge): coverage
    asks which reference grasps a method finds *working* grasps near; EMD compares the whole
    generated distribution with the reference one."""
    metrics: dict[str, Any] = {}
    per_grasp: dict[str, list] = {}
    outcome = None
    keep = torch.ones(len(grasps), dtype=torch.bool)
    if judge is not None:
        start = time.perf_counter()
        outcome = as_outcome(judge(grasps, obj), len(grasps))
        metrics["judge_time_per_grasp_s"] = (time.perf_counter() - start) / max(len(grasps), 1)
        metrics.update(success_rates(outcome))
        per_grasp["success"] = outcome.success.tolist()
        keep = torch.from_numpy(outcome.success.copy())
    depth_mm = 1000 * penetration_depth(hand, obj, grasps)
    per_grasp["penetration_mm"] = depth_mm.tolist()
    metrics["penetration_mean_mm"] = float(depth_mm.mean()) if len(depth_mm) else float("nan")
    metrics["penetration_max_mm"] = float(depth_mm.max()) if len(depth_mm) else float("nan")
    names, counts = contact_counts(hand, obj, grasps, threshold=config.contact_threshold)
    metrics["contacts"] = contact_summary(names, counts)
    per_grasp["contacts"] = counts.sum(dim=1).tolist()
    metrics.update(force_metrics(grasps, obj, hand, friction=config.friction,
                                 density=config.object_density, mass=config.object_mass,
                                 threshold=config.contact_threshold, per_grasp=per_grasp))
    kept = grasps[keep.nonzero()[:, 0]]
    metrics["diversity"] = diversity(kept)
    metrics["diversity"]["over"] = "successful grasps" if judge is not None else "all grasps"
    if reference is not None:
        metrics["coverage"] = coverage(kept, reference, config.distance)
        metrics["emd"] = earth_movers_distance(grasps, reference, config.distance) if len(grasps) else None
    return ObjectResult(obj.name, len(grasps), metrics, per_grasp), outcome


def _mean(values: list) -> float:
    finite = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def summarise(results: list[ObjectResult], outcomes: list, all_grasps: list[Grasp]) -> dict[str, Any]:
    """Summary over objects: rates and penetration pooled over all grasps, diversity and
    distribution figures averaged over objects, PCA pooled over all grasps (DexGraspBench)."""
    depths = [d for r in results for d in r.per_grasp["penetration_mm"]]
    s: dict[str, Any] = {"n_objects": len(results), "n_grasps": sum(r.n_grasps for r in results)}
    if outcomes and all(o is not None for o in outcomes):
        pooled = success_rates(merge_outcomes(outcomes))
        s["success_rate"] = pooled["success_rate"]
        s["direction_rates"] = pooled["direction_rates"]
        s["success_rate_object_mean"] = _mean([r.metrics["success_rate"] for r in results])
    s["penetration_mean_mm"] = float(np.mean(depths)) if depths else float("nan")
    s["penetration_max_mm"] = float(np.max(depths)) if depths else float("nan")
    for key in ("contacts_per_grasp", "fingers_in_contact"):
        weighted = [r.metrics["contacts"][key] * r.n_grasps for r in results if r.n_grasps]
        s[key] = float(np.sum(weighted) / max(s["n_grasps"], 1))
    for key in ("joint_std_rad", "rotation_diversity_deg"):
        s[key] = _mean([r.metrics["diversity"][key] for r in results])
    if all_grasps:
        s["pca_cumulative"] = pca_explained_variance(torch.cat([pose_features(g) for g in all_grasps]))
    for key in ("coverage", "friction_violation_rate", "wrench_residual", "q1_mean",
                "sample_time_per_grasp_s", "judge_time_per_grasp_s"):
        values = [r.metrics[key] for r in results if key in r.metrics]
        if values:
            s[key] = _mean(values)
    emds = [r.metrics["emd"]["emd"] for r in results if r.metrics.get("emd")]
    if emds:
        s["emd"] = _mean(emds)
    return s


def evaluate(source, objects: Iterable[Any], *, judge=None, n: int | None = 100,
             generator: torch.Generator | None = None,
             references: Mapping[str, Grasp] | None = None, method: str | None = None,
             config: EvalConfig = EvalConfig(), settings: Mapping[str, Any] | None = None) -> Report:
    """Evaluate a grasp generator, or given grasp sets, on ``objects``.

    Args:
        source: a GraspSampler (sampled ``n`` times per object from a cloud of the object),
            a mapping object id -> Grasp, or one Grasp (for a single object). Given sets are
            judged whole when ``n`` is None, else ``n`` grasps are drawn from them (the oracle row).
        objects: object ids, mesh paths, ObjectModels or (ObjectModel, cloud) pairs; clouds
            missing are sampled on the surface (``config.cloud_points``) with ``generator``.
        judge: ``judge(grasp, obj) -> JudgeOutcome`` or a (B,) bool array; None skips the
            success metrics (diversity is then over all grasps).
        n: grasps per object.
        generator: every random draw (clouds, sampling); None uses a fresh generator seeded 0.
        references: object id -> reference grasps for coverage and EMD.
        method: name written in the report (default: the source's class name).
        config: metric settings. settings: extra entries for the report (e.g. the preset).
    """
    generator = torch.Generator().manual_seed(0) if generator is None else generator
    entries = resolve_objects(objects)
    require(not isinstance(source, Grasp) or len(entries) == 1,
            f"one Grasp set was given for {len(entries)} objects; give a mapping object id -> Grasp")
    from equigrasp.hands import get_hand

    results, outcomes, all_grasps, hands = [], [], [], {}
    enabled = config.progress if config.progress is not None else len(entries) > 1
    with Progress(len(entries), "evaluate", enabled=enabled) as progress:
        for obj, cloud in entries:
            if cloud is None and not isinstance(source, (Grasp, Mapping)):
                cloud = _cloud(obj, config, generator)
            grasps, sample_time = _grasps_for(source, obj, cloud, n, generator)
            if grasps.hand not in hands:
                hands[grasps.hand] = get_hand(grasps.hand)
            reference = None if references is None else references.get(obj.name)
            result, outcome = evaluate_object(obj, grasps, hands[grasps.hand], judge=judge,
                                              reference=reference, config=config)
            if sample_time is not None:
                result.metrics["sample_time_per_grasp_s"] = sample_time
            results.append(result)
            outcomes.append(outcome)
            all_grasps.append(grasps)
            progress(1)
    hand_names = sorted(hands)
    require(len(hand_names) == 1, f"grasps of several hands {hand_names} in one evaluation; "
                                  "evaluate each hand separately")
    name = method or ("grasp sets" if isinstance(source, (Grasp, Mapping)) else type(source).__name__)
    judge_name = None if judge is None else getattr(judge, "name", getattr(judge, "__name__", type(judge).__name__))
    all_settings = {"n": n, "judge": judge_name,
                    **dataclasses.asdict(config), **dict(settings or {})}
    return Report(name, hand_names[0], all_settings, summarise(results, outcomes, all_grasps), results)

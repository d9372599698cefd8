"""One object's dexterous dataset shard: synthesise candidates, judge every one, keep them labelled.

:func:`dexterous_shard` runs :func:`~equigrasp.data.synthesis.optimise.synthesise` on one object
(in rounds of ``batch_size`` until enough candidates passed),
clips the joints into the hand's limits and rounds the grasps to float32 (so the judge sees
exactly what the shard stores), shake-tests every candidate with the shared judge, and returns a
:class:`~equigrasp.data.shards.Shard` with

* labels: ``success`` (passed the judge) and the judge's ``reason`` per grasp;
* metrics (B,): ``energy`` (weighted total), ``energy_<term>`` for each named term (the
  optimiser's final state, before the joints are clipped into their limits),
  ``penetration`` (deepest hand-in-object depth from the exact object SDF, m, the metric of
  :mod:`equigrasp.eval`), ``q1`` (Ferrari-Canny of the hand's contacts, as the evaluation
  computes it), ``closing_displacement``; and (B, 6), in ``DIRECTIONS`` order,
  ``shake_displacement`` (m), ``shake_rotation`` (rad), ``shake_passed`` (0/1);
* the grasps' ``contacts`` and ``normals``: the chosen contact candidates projected onto the
  object, with the outward surface normal there;
* ``sim_penetration_<judge>`` (B,) m: the deepest hand-object penetration the judge's simulator
  measured at the grasp pose;
* with ``also_judge``: ``judge_<preset>`` (B,) 0/1 and ``sim_penetration_<preset>``, the verdict
  of each further shake-test preset on the same stored grasps, its pass count in
  ``attrs["judge_passed"]`` and its time in ``attrs["also_judge_seconds"]``;
* ``attrs["judge_presets"]``: the identity of the judge and of each further preset
  (:func:`~equigrasp.sim.preset_record`), so stale labels are found when a preset changes.

The seed of an object's run is derived from ``seed`` and the object id (stable across runs and
machines), so shards do not depend on which worker ran them or in what order.

Shortcuts (issue 16, BENCHMARKS.md "Synthesis"): with ``library`` (a
:class:`~equigrasp.data.synthesis.flywheel.GraspLibrary`) each round starts from the library's
passing grasps moved onto the object (``attrs["method"] = "flywheel-annealing"``,
``attrs["flywheel"]`` names the source folder and objects); ``config.prune_steps`` drops
candidates early; ``config.judge_below`` judges only candidates of final energy at most that.
Only judged candidates are stored: ``attrs["synthesised"]`` counts every candidate started,
``attrs["candidates"]`` every one judged.
"""

from __future__ import annotations

import json
import time
import zlib
from collections import Counter
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import torch

from equigrasp.data.labels import judge_metrics, preset_records
from equigrasp.data.shards import SIM_PENETRATION_PREFIX, Shard, thin_failed
from equigrasp.data.synthesis.config import SynthesisConfig
from equigrasp.data.synthesis.energy import (
    TERM_NAMES,
    SynthesisProblem,
    chosen_contacts,
)
from equigrasp.data.synthesis.optimise import SynthesisResult, synthesis_device, synthesise
from equigrasp.errors import InvalidInputError, require_int
from equigrasp.metrics.contact import penetration_depth
from equigrasp.metrics.forces import hand_q1
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand
from equigrasp.objects import load_object
from equigrasp.sim import DIRECTIONS, get_preset, judge_grasps, stale_fields


def object_seed(seed: int, object_id: str) -> int:
    """Seed of one object's run: stable in ``seed`` and ``object_id`` (crc32, not Python's hash)."""
    return (int(seed) * 1_000_003 + zlib.crc32(object_id.encode())) % (2**63)


def dexterous_shard(hand_name: str, object_id: str, config: SynthesisConfig | None = None, *,
                    seed: int = 0, judge: str = "default", target_passed: int | None = None,
                    max_rounds: int = 1, keep_failed: int | None = None, also_judge: Sequence[str] = (),
                    obj=None, hand=None, previous: Shard | None = None, library=None,
                    device: str | torch.device = "cpu") -> Shard:
    """Synthesise rounds of ``config.batch_size`` grasps of ``hand_name`` on ``object_id`` and
    judge them all, until ``target_passed`` grasps have passed or ``max_rounds`` rounds are done.

    Args:
        hand_name: a registered dexterous hand; object_id: a built-in object id (or the id to
            record for ``obj``).
        config: synthesis weights and schedule (None: :class:`SynthesisConfig` defaults).
        seed: base seed (see :func:`object_seed`; round r uses ``object_seed(seed, id) + r``).
        judge: shake-test preset (``docs/evaluation.md``): ``labels/success``.
        also_judge: further presets; each stores its verdict as metric ``judge_<preset>``.
        target_passed: stop once this many candidates passed (None: run ``max_rounds``).
        max_rounds: at most this many rounds.
        keep_failed: keep every passing candidate but only the first this many failing ones
            (:func:`~equigrasp.data.shards.thin_failed`; None keeps all, or as many as
            ``previous`` kept). ``attrs`` count every candidate judged.
        obj, hand: prebuilt models (else loaded from the ids).
        previous: a shard this function made earlier for the same object and options but with a
            smaller ``target_passed`` or ``max_rounds``: its rounds are kept and the run goes on
            from the next one. Round r depends only on (seed, object, r), so the result equals
            a fresh run with the new limits (tested), only sooner.
        library: a :class:`~equigrasp.data.synthesis.flywheel.GraspLibrary`: start every round
            from its grasps (the flywheel) instead of the random initialisation.
        device: where the optimiser runs (:func:`~equigrasp.data.synthesis.optimise.synthesis_device`;
            the draws and the judge stay on the CPU).
    """
    config = SynthesisConfig() if config is None else config
    if int(max_rounds) < 1 or (target_passed is not None and int(target_passed) < 1):
        raise InvalidInputError(f"need max_rounds >= 1 and target_passed >= 1 or None, got {max_rounds}, "
                                f"{target_passed}")
    keep_failed = None if keep_failed is None else require_int(keep_failed, "keep_failed", 0)
    also_judge = check_also_judge(judge, also_judge)
    hand = get_hand(hand_name) if hand is None else hand
    obj = load_object(object_id) if obj is None else obj
    base = object_seed(seed, object_id)
    generator = torch.Generator().manual_seed(base)
    device = synthesis_device(device)
    problem = SynthesisProblem.build(hand, obj, config, generator, device=device)
    pool, flywheel = library.pool(object_id, obj) if library is not None else (None, None)
    if flywheel is not None:
        flywheel = {"from": str(library.root)} | flywheel
    rounds: list[Shard] = [] if previous is None else [_check_previous(previous, object_id, base, config, judge,
                                                                        also_judge, flywheel)]
    kept_before = None if previous is None else previous.attrs.get("keep_failed")
    if kept_before is not None:  # a thinned shard stays thinned; what it dropped cannot come back
        if keep_failed is not None and keep_failed > kept_before:
            raise InvalidInputError(f"the earlier shard of {object_id} kept only {kept_before} failing grasps; "
                                    f"it cannot be topped up to keep {keep_failed}, build it again")
        keep_failed = kept_before if keep_failed is None else keep_failed
    done = 0 if previous is None else int(previous.attrs["rounds"])
    while done < max_rounds and not (target_passed is not None and
                                     sum(int(r.success.sum()) for r in rounds) >= target_passed):
        generator = torch.Generator().manual_seed(base + done)
        start = None if pool is None else library.starts(object_id, obj, hand, config, generator, pool)
        rounds.append(_round(hand_name, hand, obj, object_id, problem, generator, judge, also_judge, start))
        done += 1
    attrs = {"method": "dexgraspnet-annealing" if flywheel is None else "flywheel-annealing", "hand": hand_name,
             "seed": int(seed), "object_seed": base, "judge": judge, "synthesis": config.record(), "rounds": done,
             "target_passed": target_passed, "max_rounds": int(max_rounds),
             "judge_presets": _current_records([judge, *also_judge], previous)}
    if flywheel is not None:
        attrs["flywheel"] = flywheel
    if device.type != "cpu":
        attrs["device"] = str(device)
    if also_judge:
        attrs["also_judge"] = list(also_judge)
    for key in ("synth_seconds", "judge_seconds", "seconds"):
        attrs[key] = sum(r.attrs[key] for r in rounds)
    attrs["candidates"] = sum(r.candidates for r in rounds)  # all judged, also those a thinned shard dropped
    attrs["synthesised"] = sum(int(r.attrs.get("synthesised", r.candidates)) for r in rounds)
    attrs["reasons"] = dict(sum((Counter(r.reason_counts()) for r in rounds), Counter()))
    if also_judge:
        attrs["judge_passed"] = {p: sum(r.judge_counts()[p] for r in rounds) for p in also_judge}
        attrs["also_judge_seconds"] = {p: sum(r.attrs["also_judge_seconds"][p] for r in rounds) for p in also_judge}
    metrics = {name: np.concatenate([r.metrics[name] for r in rounds]) for name in rounds[0].metrics}
    shard = Shard(Grasp.cat([r.grasp for r in rounds]), np.concatenate([r.success for r in rounds]),
                  tuple(x for r in rounds for x in r.reason), metrics, attrs)
    return shard if keep_failed is None else thin_failed(shard, keep_failed)


def check_also_judge(judge: str, also_judge: Sequence[str]) -> tuple[str, ...]:
    """``also_judge`` as a tuple of known presets, each once and none equal to ``judge``."""
    if isinstance(also_judge, str):
        raise InvalidInputError(f"also_judge must be a list of presets, got the string {also_judge!r}")
    presets = tuple(also_judge)
    for preset in presets:
        get_preset(preset)  # unknown names fail here, listing the presets
    if judge in presets or len(set(presets)) != len(presets):
        raise InvalidInputError(f"also_judge={list(presets)} must name each preset once and not the judge "
                                f"{judge!r} itself (its verdict is labels/success)")
    return presets


def _current_records(presets: Sequence[str], previous: Shard | None) -> dict[str, dict]:
    """``attrs["judge_presets"]`` of a shard made of new rounds and ``previous``'s: a preset whose
    verdicts in ``previous`` came from another version of it (or are unrecorded) gets no record,
    so the mixed verdicts read as stale (``equigrasp relabel`` remakes them)."""
    records = preset_records(presets)
    if previous is None:
        return records
    earlier = previous.attrs.get("judge_presets") or {}
    return {p: r for p, r in records.items() if not stale_fields(earlier.get(p), p)}


def _check_previous(previous: Shard, object_id: str, base: int, config: SynthesisConfig, judge: str,
                    also_judge: tuple[str, ...], flywheel: dict | None = None) -> Shard:
    """``previous`` must come from the same object, seed, config, judges and flywheel sources
    (else its rounds differ)."""
    attrs = previous.attrs
    same = (attrs.get("object_seed") == base and attrs.get("synthesis") == json.loads(json.dumps(config.record()))
            and attrs.get("judge") == judge and previous.grasp.object_id == object_id
            and tuple(attrs.get("also_judge", ())) == also_judge
            and attrs.get("flywheel") == json.loads(json.dumps(flywheel)))
    if not same or not isinstance(attrs.get("rounds"), int):
        raise InvalidInputError(f"the earlier shard of {object_id} was made with other options (seed, synthesis "
                                "config or judges); it cannot be extended, build it again")
    counts = previous.judge_counts() or {}
    unknown = [p for p in also_judge if p not in counts]
    if unknown:  # verdicts added by `equigrasp relabel` after thinning: known on the kept rows only
        raise InvalidInputError(f"the earlier shard of {object_id} holds no exact count of the candidates passing "
                                f"{', '.join(unknown)} (its verdicts came from `equigrasp relabel` after it was "
                                "thinned, and the candidates it dropped were never judged by them); it cannot be "
                                "extended, build it again")
    return previous


def _round(hand_name: str, hand, obj, object_id: str, problem: SynthesisProblem, generator: torch.Generator,
           judge: str, also_judge: tuple[str, ...] = (), start: Grasp | None = None) -> Shard:
    """One batch: synthesise (from ``start`` if given), keep the candidates the energy gate lets
    through, clip joints, round to float32, judge, measure."""
    config = problem.config
    began = time.perf_counter()
    result = synthesise(hand, obj, config, generator=generator, problem=problem, start=start)
    synth_seconds = time.perf_counter() - began
    if config.judge_below is not None:
        result = _gated(result, result.energy <= config.judge_below)

    limits = hand.joint_limits.to(result.joints.dtype)
    joints = torch.minimum(torch.maximum(result.joints, limits[:, 0]), limits[:, 1])
    pose = hand.pose(result.rotation, result.translation, joints)
    contacts = chosen_contacts(pose, result.contact_index).detach()
    on_surface, normals = obj.closest_points(contacts)
    grasp = Grasp(hand_name, result.rotation.float(), result.translation.float(), joints.float(),
                  tuple(hand.joint_names), contacts=on_surface.float(), normals=normals.float(),
                  object_id=object_id)

    began = time.perf_counter()
    verdicts = judge_grasps(grasp, obj, judge, hand=hand, backend="serial") if len(grasp) else []
    judge_seconds = time.perf_counter() - began
    preset = get_preset(judge)
    metrics = {
        "energy": result.energy.numpy(),
        **{f"energy_{n}": result.terms[n].numpy() for n in TERM_NAMES},
        "penetration": penetration_depth(hand, obj, grasp).numpy(),
        "q1": hand_q1(hand, obj, grasp, friction=preset.friction[0]),
        "closing_displacement": np.array([v.closing_displacement for v in verdicts], dtype=np.float64),
        "shake_displacement": _rows([v.displacements for v in verdicts]),
        "shake_rotation": _rows([v.rotations for v in verdicts]),
        "shake_passed": _rows([v.passed for v in verdicts]).astype(np.float32),
        f"{SIM_PENETRATION_PREFIX}{judge}": np.array([v.penetration for v in verdicts], dtype=np.float32),
    }
    extra, extra_seconds = judge_metrics(grasp, obj, also_judge, hand=hand)
    metrics |= extra
    attrs = {"synth_seconds": synth_seconds, "judge_seconds": judge_seconds,
             "seconds": synth_seconds + judge_seconds + sum(extra_seconds.values()),
             "synthesised": config.batch_size}
    if also_judge:
        attrs["also_judge_seconds"] = extra_seconds
    return Shard(grasp, np.array([v.success for v in verdicts], dtype=bool), tuple(v.reason for v in verdicts),
                 metrics, attrs)


def _rows(values: list[np.ndarray]) -> np.ndarray:
    """(B, 6) stacked per-direction values; (0, 6) for no grasps."""
    return np.stack(values) if values else np.zeros((0, len(DIRECTIONS)))


def _gated(result: SynthesisResult, judged: torch.Tensor) -> SynthesisResult:
    """``result`` with only the rows where ``judged`` (B,) bool (history and timings kept)."""
    rows = torch.nonzero(judged).flatten()
    kept = result.kept[rows] if result.kept is not None else rows
    return replace(result, rotation=result.rotation[rows], translation=result.translation[rows],
                   joints=result.joints[rows], contact_index=result.contact_index[rows],
                   terms={n: t[rows] for n, t in result.terms.items()}, energy=result.energy[rows], kept=kept)

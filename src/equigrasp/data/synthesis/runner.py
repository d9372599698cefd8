"""``equigrasp synth``: build a dataset folder, one task (and one shard) per object.

Each task synthesises and judges one object (:func:`~equigrasp.data.synthesis.pipeline.
dexterous_shard`, or :func:`~equigrasp.data.synthesis.antipodal.panda_shard` for the Panda
hand) and writes its shard atomically itself, so:

* a rerun skips every object whose shard exists (a shard that exists is complete);
* a rerun with a larger ``target_passed`` or ``max_rounds`` tops up the shards below the new
  limits with further rounds (the same shards a fresh build with those limits makes);
* ``keep_failed`` keeps every passing candidate and the first that many failing ones per object
  (:func:`~equigrasp.data.shards.thin_failed`, counts of all in the shard's attrs); a rerun with
  a smaller ``keep_failed`` thins the finished shards the same way, without synthesising;
* a run killed at any moment, even with SIGKILL, loses only the objects in progress (the
  rerun deletes their half-written temporary files);
* the parent rebuilds ``index.json`` from the shards after every finished object;
* ``splits.json`` (object-level train / val / test, :func:`~equigrasp.data.dataset.make_splits`)
  is written once, from the whole object list, before the first object is made;
* ``scales`` adds every selected object at each scale (ids ``<base>@<scale>``); the hand's
  graspable range drops the instances it cannot hold, base objects included, and the index
  records which and why (:func:`~equigrasp.data.synthesis.selection.build_objects`);
* with scales or ``splits_from``, the splits are made over base objects
  (:func:`~equigrasp.data.splits.grouped_splits`: all scales of one object share a split, and
  ``splits_from``'s objects keep their split there), ``subsets.json`` holds nested training
  subsets, and objects are made test first, then val, then train in subset order;
* ``also_judge`` judges every candidate with further shake-test presets too (metrics
  ``judge_<preset>``; thinning keeps every candidate that passes any judge).
* ``only`` restricts a run to some splits or nested subsets of the folder (``train_150``,
  ``test,val``), so the training objects can be made first; such a run may use another
  synthesis config or flywheel source than the folder's earlier runs (each shard records its
  own, and the index's ``parts`` records which run made which objects). A top-up is refused
  before any work unless its config is the one its shard was made with.

The objects run on the one parallel executor (:func:`equigrasp.parallel.parallel_outcomes`, one
object per task, reported as each finishes): a local process pool (``spawn``ed workers, one torch
thread each; one worker runs in this process) by default, Ray tasks when ``ray_address`` is given
(``"local"`` runs Ray in this machine, the tests use it).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from equigrasp.data.shards import (
    dataset_lock,
    finished_objects,
    load_index,
    read_shard,
    remove_stale_temporaries,
    shard_path,
    thin_failed,
    write_index,
    write_shard,
)
from equigrasp.data.synthesis.config import SynthesisConfig
from equigrasp.data.synthesis.optimise import synthesis_device
from equigrasp.data.synthesis.selection import build_objects, select_objects  # noqa: F401 (select_objects: re-exported)
from equigrasp.errors import EquigraspError, InvalidInputError, require_int
from equigrasp.parallel import parallel_outcomes
from equigrasp.progress import Progress


def synthesise_object(hand_name: str, object_id: str, out: str, config: SynthesisConfig | None,
                      seed: int, judge: str, target_passed: int | None = None, max_rounds: int = 1,
                      keep_failed: int | None = None, also_judge: Sequence[str] = (),
                      flywheel_from: str | None = None, device: str = "cpu", extend: bool = False, *,
                      judge_name: str | None = None) -> dict:
    """One task: make the object's shard (``extend``: top up the one in ``out``; ``flywheel_from``:
    start from that dataset's training grasps; ``judge_name``: the test that labels it, one of
    :func:`label_judges`, default the hand's) and write it; returns its index entry."""
    import torch

    torch.set_num_threads(1)  # as the executor's workers run (it restores the caller's when run in its process)
    judge_name = check_label_judge(hand_name, judge_name)
    if hand_name == "panda":
        from equigrasp.data.synthesis.antipodal import (
            DATASET_CONFIG,
            NoCandidatesError,
            panda_shard,
        )

        try:
            shard = panda_shard(object_id, DATASET_CONFIG, seed=seed, judge_preset=judge, judge_name=judge_name,
                                workers=1)
        except NoCandidatesError as exc:  # e.g. wider than the gripper everywhere: recorded, not retried
            shard = empty_shard(hand_name, object_id, str(exc))
        if also_judge and len(shard.grasp):
            shard = _judged_also(shard, also_judge)
        if keep_failed is not None:
            shard = thin_failed(shard, keep_failed)
    else:
        from equigrasp.data.synthesis.flywheel import GraspLibrary
        from equigrasp.data.synthesis.pipeline import dexterous_shard

        previous = read_shard(shard_path(out, object_id)) if extend else None
        library = None if flywheel_from is None else GraspLibrary(flywheel_from)
        shard = dexterous_shard(hand_name, object_id, config or SynthesisConfig(), seed=seed, judge=judge,
                                target_passed=target_passed, max_rounds=max_rounds, keep_failed=keep_failed,
                                also_judge=also_judge, previous=previous, library=library, device=device)
    write_shard(shard_path(out, object_id), shard)
    return {"object_id": object_id, "grasps": len(shard.grasp), "candidates": shard.candidates,
            "passed": int(shard.success.sum()), "judge_passed": shard.judge_counts() or {},
            "seconds": shard.attrs.get("seconds", float("nan"))}


def label_judges(hand_name: str) -> tuple[str, ...]:
    """The judges (by their names in the judge registry, :mod:`equigrasp.eval.judges`) that can
    label this hand's candidates, its default first: ``lift`` or ``shake`` for the Panda's
    antipodal grasps, ``shake`` for the dexterous hands (the lift test holds parallel-jaw grasps)."""
    if hand_name != "panda":
        return ("shake",)
    from equigrasp.data.synthesis.antipodal import PANDA_JUDGES

    return PANDA_JUDGES


def check_label_judge(hand_name: str, judge_name: str | None) -> str:
    """``judge_name`` (None: the hand's default) if it can label ``hand_name``'s candidates, else a
    clear error naming those that can."""
    allowed = label_judges(hand_name)
    if judge_name is None:
        return allowed[0]
    if judge_name not in allowed:
        raise InvalidInputError(f"judge {judge_name!r} cannot label {hand_name} grasps; choose "
                                f"{' or '.join(allowed)} (--judge-name; the lift test holds parallel-jaw grasps only)")
    return judge_name


def _judged_also(shard, also_judge: Sequence[str]):
    """A panda shard with the verdicts of the further presets added (``judge_<preset>``)."""
    from equigrasp.data.labels import judge_metrics, preset_records
    from equigrasp.data.shards import Shard
    from equigrasp.hands import get_hand

    metrics, seconds = judge_metrics(shard.grasp, shard.object_id, also_judge, hand=get_hand(shard.grasp.hand))
    attrs = shard.attrs | {"also_judge": list(also_judge), "also_judge_seconds": seconds,
                           "seconds": shard.attrs.get("seconds", 0.0) + sum(seconds.values()),
                           "judge_presets": dict(shard.attrs.get("judge_presets") or {}) | preset_records(also_judge)}
    return Shard(shard.grasp, shard.success, shard.reason, shard.metrics | metrics, attrs)


def empty_shard(hand_name: str, object_id: str, reason: str):
    """A shard with no grasps for an object that admits none; ``attrs["skipped"]`` says why."""
    import torch

    from equigrasp.data.shards import Shard
    from equigrasp.grasp import Grasp
    from equigrasp.hands import get_hand

    hand = get_hand(hand_name)
    grasp = Grasp(hand_name, torch.zeros(0, 3, 3), torch.zeros(0, 3), torch.zeros(0, hand.dof), hand.joint_names,
                  object_id=object_id)
    return Shard(grasp, np.zeros(0, dtype=bool), (), {}, {"skipped": reason, "seconds": 0.0})


# What a resumed run must share with the shards already in its folder; the limits may only grow.
_BUILD_KEYS = ("hand", "seed", "judge", "synthesis", "splits_from")
# Compared also with an index written before the key existed (and ``judge_name``, whose default is the hand's).
_BUILD_DEFAULTS = {"also_judge": [], "flywheel_from": None}
_LIMIT_KEYS = ("target_passed", "max_rounds")
_SHRINK_KEYS = ("keep_failed",)  # may only shrink: what a thinned shard dropped cannot come back
_PART_KEYS = ("synthesis", "flywheel_from")  # may differ between runs that name their objects (``only``)


def run_synthesis(hand_name: str, objects: str | Sequence[str], out: str | os.PathLike, *,
                  config: SynthesisConfig | None = None, seed: int = 0, judge: str = "default",
                  judge_name: str | None = None, target_passed: int | None = None, max_rounds: int = 1,
                  keep_failed: int | None = None,
                  scales: Sequence[float] = (), also_judge: Sequence[str] | None = None,
                  splits_from: str | os.PathLike | None = None, flywheel_from: str | os.PathLike | None = None,
                  device: str = "cpu", only: Sequence[str] = (), workers: int | None = None,
                  ray_address: str | None = None, info: dict | None = None, stream=None) -> dict:
    """Make the shards of every selected object not yet in ``out``; returns the index.

    Args:
        hand_name: registered hand; objects: a spec for :func:`select_objects`.
        out: the dataset folder (created). One run at a time per folder (a lock file says so).
        config: dexterous synthesis config (ignored for ``panda``).
        seed: base seed; judge: shake-test preset (``labels/success`` of dexterous hands; the
            panda's ``judge_<preset>`` metric, or its labels with ``judge_name="shake"``).
        judge_name: the judge registry's test that labels the candidates (``labels/success``),
            one of :func:`label_judges`: ``lift`` (panda's default) or ``shake`` (the dexterous
            hands' default and only choice).
        scales: also build every selected object at these scales. Objects and instances outside
            the hand's graspable range are left out either way (:func:`build_objects`; index
            ``info["out_of_range"]`` says which and why).
        also_judge: further shake-test presets; each candidate's verdict is metric
            ``judge_<preset>`` and thinning keeps every candidate that passes any judge. None
            (the default): a new folder gets every preset but ``judge`` (both verdicts per
            candidate), a resumed one the presets it was built with.
        splits_from: a dataset folder whose base objects keep their split here (test stays
            test); with it or with scales the splits are made over base objects
            (:func:`~equigrasp.data.splits.grouped_splits`) and ``subsets.json`` is written.
        flywheel_from: a dataset folder whose training objects' passing grasps start every
            candidate (:mod:`~equigrasp.data.synthesis.flywheel`; use a preset made for it, e.g.
            ``flywheel``). It must not be ``out`` itself (its objects change as the build runs).
        device: where the dexterous optimiser runs (``cpu``, the reference, or ``cuda[:N]``: then
            use one worker per GPU and a larger ``config.batch_size``); not a build option (a
            resume may use another device).
        only: names of splits (``train``, ``val``, ``test``) or of ``subsets.json``'s subsets
            (``train_150``): make only those objects in this run. Not a build option; such a run
            may use another ``config`` and ``flywheel_from`` than the folder's (see the module).
        target_passed, max_rounds: dexterous hands synthesise rounds of ``config.batch_size``
            per object until ``target_passed`` passed or ``max_rounds`` rounds ran.
        keep_failed: keep every passing candidate and only the first this many failing ones per
            object (None: all); a rerun with a smaller value thins the finished shards.
        workers: local processes (default: the CPUs this process may use), or Ray tasks in flight.
        ray_address: None for the local pool; ``"local"`` or a cluster address for Ray.
        info: stored in the index (what built it).

    An object whose task fails is reported and recorded under the index's ``"failed"`` (with
    the error); the others go on, and at the end :class:`SynthesisFailed` is raised (a rerun
    retries exactly the failed objects). Raises InvalidInputError before any work if the
    options are invalid, or if ``out`` holds shards built with other options.
    """
    from equigrasp.data.synthesis.pipeline import check_also_judge
    from equigrasp.hands import get_hand
    from equigrasp.sim import get_preset

    get_hand(hand_name)  # unknown names fail here, before any worker starts
    get_preset(judge)
    judge_name = check_label_judge(hand_name, judge_name)
    also_judge = list(check_also_judge(judge, _default_also_judge(out, judge) if also_judge is None else also_judge))
    if int(max_rounds) < 1 or (target_passed is not None and int(target_passed) < 1):
        raise InvalidInputError(f"need max_rounds >= 1 and target_passed >= 1, got {max_rounds}, {target_passed}")
    if keep_failed is not None:
        keep_failed = require_int(keep_failed, "keep_failed", 0)
    if workers is not None:
        require_int(workers, "workers")
    ids, scales, out_of_range = build_objects(hand_name, objects, scales)
    earlier = _earlier_splits(splits_from) if splits_from is not None else None
    if flywheel_from is not None:
        _check_flywheel(hand_name, flywheel_from, out)
    elif hand_name != "panda" and config is not None and config.first_step > 0:
        raise InvalidInputError(f"the synthesis config starts its schedule at step {config.first_step}, which needs "
                                "starts from solved objects: give --flywheel-from DIR (e.g. datasets/shadow-v1)")
    device = str(synthesis_device(device))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"hand": hand_name, "objects": ids, "seed": seed, "judge": judge, "judge_name": judge_name,
            "also_judge": also_judge,
            "scales": scales, "splits_from": None if splits_from is None else str(splits_from),
            "flywheel_from": None if flywheel_from is None else str(flywheel_from),
            "target_passed": target_passed, "max_rounds": max_rounds, "keep_failed": keep_failed,
            "out_of_range": out_of_range,
            "synthesis": (config or SynthesisConfig()).record() if hand_name != "panda" else None} | (info or {})
    stream = sys.stderr if stream is None else stream
    with dataset_lock(out):
        done = finished_objects(out)
        # the folder's index info, read once (None: a new folder)
        old = load_index(out).get("info", {}) if done and (out / "index.json").exists() else None
        _check_resume(out, meta, old, parted=bool(only))
        meta = _with_history(meta, old or {})
        remove_stale_temporaries(out)  # a killed writer's; the lock rules out a live one
        grouping = earlier if earlier is not None else ({} if scales else None)  # None: v1's make_splits
        _write_splits(out, ids, seed, earlier=grouping, earlier_from=meta["splits_from"])
        ids = _in_build_order(out, ids)
        instances = len(ids)  # before ``only``: what the folder holds
        run_options = {k: meta[k] for k in _PART_KEYS}  # this run's, also where the folder records others
        if only:
            ids = _selected(out, ids, only)
            meta = _with_part(meta, only, old or {})
        short = [] if hand_name == "panda" else [i for i in ids if i in done and
                                                 _below_limits(done[i], target_passed, max_rounds)]
        if only and short:
            _check_top_ups(done, short, run_options)
        todo = [(i, False) for i in ids if i not in done] + [(i, True) for i in short]
        write_index(out, meta)  # records keep_failed before any shard is thinned (a kill in between stays refusable)
        thinned = _thin_finished(done, set(short), keep_failed)
        if out_of_range["count"]:
            print(f"synth {hand_name}: {out_of_range['count']} of {out_of_range['count'] + instances} objects left out, "
                  "outside the hand's graspable range: "
                  + ", ".join(f"{n} {why}" for why, n in out_of_range["reasons"].items()), file=stream)
        print(f"synth {hand_name}: {len(ids)} objects" + (f" (--only {','.join(only)})" if only else "")
              + f", {len(ids) - len(todo)} already done, "
              f"{len(todo) - len(short)} to make, {len(short)} to top up"
              + (f", {thinned} thinned to {keep_failed} failing grasps" if thinned else "") + f" -> {out}", file=stream)
        shared = {"hand_name": hand_name, "out": str(out), "config": config, "seed": seed, "judge": judge,
                  "judge_name": judge_name, "target_passed": target_passed, "max_rounds": max_rounds,
                  "keep_failed": keep_failed, "also_judge": also_judge, "flywheel_from": run_options["flywheel_from"],
                  "device": device}
        progress = Progress(len(todo), "objects", stream=stream, enabled=bool(todo))
        failed: dict[str, str] = {}
        backend = "process" if ray_address is None else "ray"
        address = None if ray_address in (None, "local") else ray_address
        for outcome in parallel_outcomes(_synthesise, todo, setup_args=(shared,), backend=backend, workers=workers,
                                         address=address, start_method="spawn", chunk=1):
            _settle(todo[outcome.index][0], outcome.result, progress, out, stream, failed)
        index = write_index(out, meta | {"failed": failed})
    if failed:
        raise SynthesisFailed(f"{len(failed)} of {len(todo)} objects failed ({', '.join(sorted(failed))}); "
                              f"see index.json 'failed' for the errors; rerun the same command to retry them")
    return index


def _default_also_judge(out: str | os.PathLike, judge: str) -> list[str]:
    """``also_judge=None``: the presets the folder ``out`` was built with, or, for a new folder,
    every preset but ``judge`` (datasets carry the verdict of every preset per candidate)."""
    from equigrasp.sim import preset_names

    if (Path(out) / "index.json").is_file():
        return list(load_index(out).get("info", {}).get("also_judge", []))
    return [p for p in preset_names() if p != judge]


class SynthesisFailed(EquigraspError):
    """Some objects of a run failed (the others were written); the message names them."""


def _check_flywheel(hand_name: str, root: str | os.PathLike, out: str | os.PathLike) -> None:
    """A flywheel source must be another dataset folder, of the same hand, with training grasps."""
    from equigrasp.data.synthesis.flywheel import GraspLibrary

    if hand_name == "panda":
        raise InvalidInputError("--flywheel-from works for the dexterous hands; panda samples antipodal grasps")
    if Path(root).resolve() == Path(out).resolve():
        raise InvalidInputError(f"--flywheel-from {root} is the folder being built; its objects change while it "
                                "runs, so the shards would depend on the order they were made in: give another "
                                "(finished) dataset folder")
    library = GraspLibrary(root)
    if library.hand not in (None, hand_name):
        raise InvalidInputError(f"--flywheel-from {root} holds {library.hand!r} grasps, not {hand_name!r}")


def _earlier_splits(root: str | os.PathLike) -> dict[str, list[str]]:
    """The splits of an earlier dataset folder (``splits_from``), read before any work."""
    from equigrasp.data.dataset import load_splits

    if not (Path(root) / "splits.json").is_file():
        raise InvalidInputError(f"--splits-from {root}: no splits.json there; give a dataset folder "
                                "made by `equigrasp synth` (e.g. datasets/shadow-v1)")
    return load_splits(root)


def _check_resume(out: Path, meta: dict, old: dict | None, *, parted: bool = False) -> None:
    """Refuse a run whose build options differ from those in the folder's index info ``old``
    (None: a new folder; ``parted``, a run with ``only``: the synthesis config and flywheel
    source may differ, :func:`_check_top_ups` checks those)."""
    if old is None:
        return
    free = _PART_KEYS if parted else ()
    defaults = _BUILD_DEFAULTS | {"judge_name": label_judges(old.get("hand", meta["hand"]))[0]}
    changed = [k for k in _BUILD_KEYS if k in old and k not in free and old[k] != meta[k]]
    changed += [k for k, default in defaults.items() if k not in free and old.get(k, default) != meta[k]]
    changed += [k for k in _LIMIT_KEYS if k in old and _limit(old[k]) > _limit(meta[k])]
    changed += [k for k in _SHRINK_KEYS if k in old and _limit(old[k]) < _limit(meta[k])]
    if changed:
        was = ", ".join(f"{k}={old.get(k, defaults.get(k))!r}" for k in changed if k != "synthesis")
        raise InvalidInputError(f"{out} holds shards built with other options ({', '.join(changed)} differ: {was}); "
                                "rerun with the same options, or choose a new --out")


def _selected(out: Path, ids: list[str], only: Sequence[str]) -> list[str]:
    """The ``ids`` in the named splits or subsets of ``out`` (in the order given)."""
    from equigrasp.data.dataset import named_splits

    groups = named_splits(out)
    unknown = [name for name in only if name not in groups]
    if unknown:
        raise InvalidInputError(f"--only {','.join(unknown)}: {out} has no such split or subset; "
                                f"choose from {', '.join(sorted(groups))}")
    chosen = {i for name in only for i in groups[name]}
    return [i for i in ids if i in chosen]


def _with_part(meta: dict, only: Sequence[str], old: dict) -> dict:
    """``meta`` with this run's part in ``parts`` (what ``only`` selected, the options that make
    it, the command; a rerun of the same part with the same options is not recorded twice, one
    with other options is added, so the record says how every shard was made); the folder's own
    options stay those of its first run (``old``: the folder's index info, {} for a new folder)."""
    part = {"only": list(only), "command": meta.get("command"), "preset": meta.get("preset")}
    part |= {k: meta[k] for k in _PART_KEYS}
    same = {k: part[k] for k in ("only", "preset", *_PART_KEYS)}
    parts = [p for p in old.get("parts", []) if {k: p.get(k) for k in same} != same]
    folder = {k: old.get(k, _BUILD_DEFAULTS.get(k)) for k in (*_PART_KEYS, "preset") if old}
    return meta | folder | {"parts": [*parts, part]}


def _check_top_ups(done: dict[str, Path], short: list[str], options: dict) -> None:
    """Before any work: every shard to top up was made with this run's synthesis config."""
    for object_id in short:
        attrs = read_shard(done[object_id], validate=False).attrs
        source = (attrs.get("flywheel") or {}).get("from")
        if attrs.get("synthesis") != options["synthesis"] or source != options["flywheel_from"]:
            raise InvalidInputError(f"{object_id}'s shard was made with another synthesis config or flywheel "
                                    f"source than this run's; top it up with the options that made it "
                                    f"(index.json 'parts'), or leave --target-passed/--max-rounds as they were")


def _with_history(meta: dict, old: dict) -> dict:
    """``meta`` with ``objects`` (every object of the folder) and ``commands`` (the commands that
    built it, in order: a folder built by a run on some objects, then another, records both);
    ``old``: the folder's index info ({} for a new folder)."""
    history = list(old.get("commands") or ([old["command"]] if old.get("command") else []))
    command = meta.get("command") or (  # a call from Python: what it did, so the recipe has no gap
        f"run_synthesis({meta['hand']!r}, {','.join(meta['objects'])!r}, seed={meta['seed']}, judge={meta['judge']!r}, "
        f"target_passed={meta['target_passed']}, max_rounds={meta['max_rounds']}, keep_failed={meta['keep_failed']}"
        + "".join(f", {k}={meta[k]!r}" for k in ("also_judge", "splits_from") if meta[k])
        + (f", judge_name={meta['judge_name']!r}" if meta["judge_name"] != label_judges(meta["hand"])[0] else "") + ")")
    if history[-1:] != [command]:
        history.append(command)
    objects = list(dict.fromkeys(list(old.get("objects", [])) + list(meta["objects"])))
    return meta | {"objects": objects, "commands": history} | ({"parts": old["parts"]} if old.get("parts") else {})


def _limit(value: int | None) -> float:
    return float("inf") if value is None else float(value)


def _thin_finished(done: dict[str, Path], skip: set[str], keep_failed: int | None) -> int:
    """Thin the finished shards (except ``skip``) not yet thinned to ``keep_failed`` (so every shard
    records its counts as a fresh build's does); returns how many were rewritten."""
    if keep_failed is None:
        return 0
    count = 0
    for object_id, path in done.items():
        shard = read_shard(path, validate=False)
        if object_id not in skip and shard.attrs.get("keep_failed") != keep_failed:
            write_shard(path, thin_failed(shard, keep_failed))
            count += 1
    return count


def _below_limits(path: Path, target_passed: int | None, max_rounds: int) -> bool:
    """Whether a dexterous shard stopped short of these limits (fewer rounds and fewer passes)."""
    shard = read_shard(path, validate=False)
    return int(shard.attrs.get("rounds", max_rounds)) < max_rounds and int(shard.success.sum()) < _limit(target_passed)


def _write_splits(out: Path, ids: list[str], seed: int, *, earlier: dict[str, list[str]] | None = None,
                  earlier_from: str | None = None) -> None:
    """Object-level splits, fixed before the first object is made; a later run must not add objects.

    ``earlier`` None: the v1 rule, :func:`~equigrasp.data.dataset.make_splits` over the ids. Else
    (an earlier dataset's splits, maybe empty): splits over base objects that keep the earlier
    dataset's, and ``subsets.json`` with that dataset's training objects first."""
    from equigrasp.data import splits as grouped
    from equigrasp.data.dataset import load_splits, make_splits, save_splits

    if not (out / "splits.json").exists():
        if earlier is None:
            save_splits(out, make_splits(ids, seed=seed))
            return
        splits = grouped.grouped_splits(ids, seed=seed, pinned=grouped.pinned_splits(earlier))
        order, subsets = grouped.nested_subsets(splits["train"], seed=seed, first=earlier.get("train", ()))
        grouped.save_subsets(out, order, subsets, seed=seed, pinned_from=earlier_from)  # before splits.json:
        save_splits(out, splits)  # a folder with splits.json has its subsets.json too
        return
    known = {i for split in load_splits(out).values() for i in split}
    extra = sorted(set(ids) - known)
    if extra:
        raise InvalidInputError(f"{out}/splits.json does not hold {len(extra)} of the requested objects "
                                f"({', '.join(extra[:3])}...); build new objects into a new --out")


def _in_build_order(out: Path, ids: list[str]) -> list[str]:
    """``ids`` in :func:`~equigrasp.data.splits.build_order` where the folder has ``subsets.json``
    (test, val, then train by subset), else as given."""
    from equigrasp.data import splits as grouped
    from equigrasp.data.dataset import load_splits

    if not (out / "subsets.json").is_file():
        return ids
    rank = {i: k for k, i in enumerate(grouped.build_order(load_splits(out), grouped.load_subset_order(out)))}
    return sorted(ids, key=lambda i: rank.get(i, len(rank)))


def _report(entry: dict, progress: Progress, out: Path, stream) -> None:
    if not shard_path(out, entry["object_id"]).is_file():
        raise InvalidInputError(f"the shard of {entry['object_id']} was written where this process cannot "
                                f"see it: {out} must be on a filesystem shared by every Ray node")
    write_index(out)
    progress()
    also = "".join(f", {preset} {n}" for preset, n in entry.get("judge_passed", {}).items())
    print(f"  {entry['object_id']}: {entry['passed']}/{entry['candidates']} passed{also} ({entry['seconds']:.0f} s); "
          f"{progress.line()}", file=stream, flush=True)


def _settle(object_id: str, result, progress: Progress, out: Path, stream, failed: dict) -> None:
    """Report one object's task: ``result()`` gives its index entry or raises its error, which is
    recorded in ``failed`` (the run goes on)."""
    try:
        entry = result()
    except Exception as exc:  # noqa: BLE001 - recorded per object, the run goes on
        failed[object_id] = f"{type(exc).__name__}: {exc}"
        progress()
        print(f"  {object_id}: FAILED ({failed[object_id]}); {progress.line()}", file=stream, flush=True)
        return
    _report(entry, progress, out, stream)


def _synthesise(state: tuple[dict], job: tuple[str, bool]) -> dict:
    """One task of the executor: ``job`` is (object id, extend), ``state`` holds the run's shared
    keyword arguments of :func:`synthesise_object`."""
    (shared,) = state
    object_id, extend = job
    return synthesise_object(object_id=object_id, extend=extend, **shared)

"""Verdicts of further shake-test presets on stored candidates: judge them, and relabel a dataset.

Each preset's verdict on a shard's grasps is metric ``judge_<preset>`` (B,) 0/1, with
``sim_penetration_<preset>`` (B,) m, the deepest hand-object penetration its simulator measured
at the grasp pose (:attr:`~equigrasp.sim.ShakeResult.penetration`), and its identity in
``attrs["judge_presets"][preset]`` (:func:`~equigrasp.sim.preset_record`).

:func:`relabel_dataset` (``equigrasp relabel DIR --preset P``) gives every shard of a dataset
folder P's verdict on every stored candidate, without synthesising: shards whose P verdict is
current (made by this version of P, :func:`~equigrasp.sim.stale_fields`) are skipped, the others
judged and rewritten atomically one by one, so a killed run loses only the shards in progress
and a rerun goes on from there. It writes nothing but the folder's shards, its ``index.json``
(the counts, ``info.also_judge`` and ``info.commands`` gain P and the command) and its lock file.

A thinned shard (:func:`~equigrasp.data.shards.thin_failed`) holds every candidate that passed a
judge and a uniform sample of those that failed them all; a verdict added later is exact on the
kept rows, and its count over every candidate is estimated from the sample
(``attrs["judge_passed_estimate"]``, see :mod:`equigrasp.data.shards`).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from equigrasp.data.shards import (
    JUDGE_PREFIX,
    SIM_PENETRATION_PREFIX,
    Shard,
    dataset_lock,
    finished_objects,
    load_index,
    read_shard,
    remove_stale_temporaries,
    write_index,
    write_shard,
)
from equigrasp.errors import EquigraspError, InvalidInputError
from equigrasp.parallel import check_backend, parallel_outcomes
from equigrasp.progress import Progress
from equigrasp.sim import get_preset, judge_grasps, preset_record, stale_fields


def judge_metrics(grasp, obj, presets: Sequence[str], *, hand) -> tuple[dict[str, np.ndarray], dict]:
    """Verdicts of shake-test presets on ``grasp`` (B grasps on ``obj``, judged serially):
    metrics ``judge_<preset>`` (B,) float32 0/1 and ``sim_penetration_<preset>`` (B,) m, and the
    seconds each preset took (scene building included)."""
    metrics, seconds = {}, {}
    for preset in presets:
        start = time.perf_counter()
        verdicts = judge_grasps(grasp, obj, preset, hand=hand, backend="serial")
        seconds[preset] = time.perf_counter() - start
        metrics[f"{JUDGE_PREFIX}{preset}"] = np.array([v.success for v in verdicts], dtype=np.float32)
        metrics[f"{SIM_PENETRATION_PREFIX}{preset}"] = np.array([v.penetration for v in verdicts], dtype=np.float32)
    return metrics, seconds


def preset_records(presets: Sequence[str]) -> dict[str, dict]:
    """``attrs["judge_presets"]`` for these presets: name -> :func:`~equigrasp.sim.preset_record`."""
    return {preset: preset_record(preset) for preset in presets}


def labels_preset(attrs: dict, hand: str | None) -> str | None:
    """The shake-test preset whose verdict is the shard's ``labels/success`` (None: the lift test
    labels it, a panda shard's default)."""
    if hand == "panda":
        return attrs.get("judge_preset", "default") if attrs.get("judge_name") == "shake" else None
    return attrs.get("judge", "default")


def stale_reasons(shard: Shard, preset: str) -> tuple[str, ...]:
    """Why ``shard``'s ``preset`` verdict must be (re)made: ``("missing",)``, the fields of the
    preset that changed since (:func:`~equigrasp.sim.stale_fields`), or () when it is current."""
    if f"{JUDGE_PREFIX}{preset}" not in shard.metrics:
        return ("missing",)
    return stale_fields((shard.attrs.get("judge_presets") or {}).get(preset), preset)


def relabel_shard(shard: Shard, preset: str, *, hand=None) -> Shard:
    """``shard`` with ``preset``'s verdict (metrics ``judge_<preset>``, ``sim_penetration_<preset>``)
    made for every stored grasp, replacing any it had; labels, rows and other metrics unchanged.

    ``attrs`` gain the preset's record (``judge_presets``), its pass count (``judge_passed``:
    exact for a shard holding every candidate; ``judge_passed_estimate`` for a thinned one),
    ``also_judge`` the preset, and ``relabel_seconds`` the time it took. Raises InvalidInputError
    for the preset that labels the shard (``labels/success``: rebuild to change it)."""
    from equigrasp.hands import get_hand

    get_preset(preset)
    if labels_preset(shard.attrs, shard.grasp.hand) == preset:
        raise InvalidInputError(f"{shard.object_id}: {preset!r} is the preset whose verdict labels this dataset "
                                "(labels/success); relabel adds the verdict of another preset")
    attrs = dict(shard.attrs)
    thinned = shard.candidates > len(shard.grasp)
    if thinned and "failed_sample_rows" not in attrs:  # the verdicts now are those the shard was thinned by
        attrs["failed_sample_rows"] = np.flatnonzero(~shard.passes_any()).tolist()
    hand = get_hand(shard.grasp.hand) if hand is None else hand
    if len(shard.grasp):
        metrics, seconds = judge_metrics(shard.grasp, shard.object_id, [preset], hand=hand)
    else:
        metrics = {f"{prefix}{preset}": np.zeros(0, np.float32) for prefix in (JUDGE_PREFIX, SIM_PENETRATION_PREFIX)}
        seconds = {preset: 0.0}
    verdict = metrics[f"{JUDGE_PREFIX}{preset}"] > 0.5
    counts = dict(shard.judge_counts() or {})
    estimates = dict(attrs.get("judge_passed_estimate") or {})
    counts.pop(preset, None)
    estimates.pop(preset, None)
    if not thinned:
        counts[preset] = int(verdict.sum())
    else:
        estimate = _estimate(verdict, attrs["failed_sample_rows"], shard.candidates)
        if estimate is not None:
            estimates[preset] = estimate
    attrs["judge_passed"] = counts
    if estimates:
        attrs["judge_passed_estimate"] = estimates
    else:
        attrs.pop("judge_passed_estimate", None)
    if preset != attrs.get("judge", attrs.get("judge_preset")):  # panda's shared judge is not an also_judge
        attrs["also_judge"] = list(dict.fromkeys([*attrs.get("also_judge", []), preset]))
    attrs["judge_presets"] = dict(attrs.get("judge_presets") or {}) | preset_records([preset])
    attrs["relabel_seconds"] = dict(attrs.get("relabel_seconds") or {}) | seconds
    return Shard(shard.grasp, shard.success, shard.reason, shard.metrics | metrics, attrs)


def _estimate(verdict: np.ndarray, sample_rows: Sequence[int], candidates: int) -> float | None:
    """Candidates of a thinned shard expected to pass ``verdict`` (B,) bool: exact on the rows
    kept because they passed a judge (all such were kept), scaled up from the uniform sample
    ``sample_rows`` on the rest; None where a sample is needed but empty."""
    in_sample = np.zeros(len(verdict), dtype=bool)
    in_sample[list(sample_rows)] = True
    failing = candidates - int((~in_sample).sum())  # candidates that failed every judge at thinning
    exact = float(verdict[~in_sample].sum())
    if failing == 0:
        return exact
    if not in_sample.any():
        return None
    return exact + float(verdict[in_sample].mean()) * failing


class RelabelFailed(EquigraspError):
    """Some shards of a relabel run failed (the others were written); the message names them."""


def relabel_dataset(root: str | os.PathLike, preset: str, *, workers: int | None = None, backend: str = "process",
                    address: str | None = None, command: str | None = None, stream=None) -> dict:
    """Give every shard of the dataset folder ``root`` ``preset``'s verdict on every stored
    candidate (module notes); returns ``{"index", "relabelled", "current", "failed", "seconds"}``.

    Args:
        root: a dataset folder (``index.json`` and ``shards/``, made by ``equigrasp synth`` or
            ``equigrasp import``). One writer at a time (the folder's lock).
        preset: a shake-test preset other than the one that labels the dataset.
        workers, backend, address: :func:`equigrasp.parallel.parallel_outcomes`, one shard per
            task (``"process"`` spawns ``workers`` processes; one worker runs in this process).
        command: recorded in the index's ``info.commands`` (default: a description of the call).

    A shard whose task fails is reported and recorded under the index's ``relabel_failed``; the
    others go on and :class:`RelabelFailed` is raised at the end (a rerun retries them).
    """
    root = Path(root)
    check_backend(backend, workers)
    get_preset(preset)  # unknown names fail here, listing the presets
    if not root.is_dir():
        raise InvalidInputError(f"{root} is not a folder; give a dataset folder made by `equigrasp synth`")
    info = dict(load_index(root).get("info", {}))  # a clear error for a folder that is not a dataset
    hand = info.get("hand")
    if labels_preset(info | {"judge_preset": info.get("judge", "default")}, hand) == preset:
        raise InvalidInputError(f"{root} is labelled by the {preset!r} preset (labels/success); relabel adds "
                                f"the verdict of another preset (--preset, one of "
                                f"{', '.join(p for p in _presets() if p != preset)})")
    stream = sys.stderr if stream is None else stream
    started = time.perf_counter()
    with dataset_lock(root, "relabel"):
        remove_stale_temporaries(root)
        shards = finished_objects(root)
        if not shards:
            raise InvalidInputError(f"{root} holds no shards (shards/*.h5); nothing to relabel")
        todo = [(object_id, str(path)) for object_id, path in shards.items()
                if stale_reasons(read_shard(path, validate=False), preset)]
        record = preset_record(preset)
        print(f"relabel {preset} ({record['sha']}): {len(shards)} shards, {len(shards) - len(todo)} current, "
              f"{len(todo)} to judge -> {root}", file=stream)
        progress = Progress(len(todo), "shards", stream=stream, enabled=bool(todo))
        failed: dict[str, str] = {}
        judged = 0
        for outcome in parallel_outcomes(_relabel_task, todo, setup_args=(preset,), backend=backend, workers=workers,
                                         address=address, start_method="spawn", chunk=1):
            object_id = todo[outcome.index][0]
            progress()
            try:
                entry = outcome.result()
            except Exception as exc:  # noqa: BLE001 - recorded per shard, the run goes on
                failed[object_id] = f"{type(exc).__name__}: {exc}"
                print(f"  {object_id}: FAILED ({failed[object_id]}); {progress.line()}", file=stream, flush=True)
                continue
            judged += entry["grasps"]
            write_index(root)
            print(f"  {object_id}: {entry['passed']}/{entry['grasps']} stored grasps pass {preset} "
                  f"({entry['seconds']:.0f} s); {progress.line()}", file=stream, flush=True)
        index = write_index(root, _with_relabel(info, preset, record, command, failed))
    if failed:
        raise RelabelFailed(f"{len(failed)} of {len(todo)} shards failed ({', '.join(sorted(failed))}); see "
                            "index.json 'info.relabel_failed' for the errors; rerun the same command to retry them")
    return {"index": index, "relabelled": len(todo), "current": len(shards) - len(todo), "grasps": judged,
            "failed": failed, "seconds": time.perf_counter() - started}


def _presets() -> tuple[str, ...]:
    from equigrasp.sim import preset_names

    return preset_names()


def _with_relabel(info: dict, preset: str, record: dict, command: str | None, failed: dict) -> dict:
    """The index info after a relabel run: ``also_judge`` holds the preset (a later ``synth`` must
    judge new candidates with it too), ``commands`` ends with the command (the rebuild recipe),
    ``relabelled`` maps the preset to its record's sha, ``relabel_failed`` the failures."""
    info = dict(info)
    if preset != info.get("judge", "default"):
        info["also_judge"] = list(dict.fromkeys([*info.get("also_judge", []), preset]))
    command = command or f"relabel_dataset(..., {preset!r})"
    commands = list(info.get("commands") or ([info["command"]] if info.get("command") else []))
    if commands[-1:] != [command]:
        commands.append(command)
    info["commands"] = commands
    info["relabelled"] = dict(info.get("relabelled") or {}) | {preset: record["sha"]}
    if failed:
        info["relabel_failed"] = failed
    else:
        info.pop("relabel_failed", None)
    return info


def _relabel_task(state: tuple[str], job: tuple[str, str]) -> dict:
    """One task of the executor: relabel the shard at ``job[1]`` and write it back atomically."""
    (preset,) = state
    object_id, path = job
    shard = read_shard(path)
    began = time.perf_counter()
    shard = relabel_shard(shard, preset)
    write_shard(path, shard)
    verdict = shard.metrics[f"{JUDGE_PREFIX}{preset}"] > 0.5
    return {"object_id": object_id, "grasps": len(shard.grasp), "passed": int(verdict.sum()),
            "seconds": time.perf_counter() - began}

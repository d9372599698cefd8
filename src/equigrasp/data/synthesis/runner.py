"""``equigrasp synth``: build a dataset folder, one task (and one shard) per object.

Each task synthesises and judges one object (:func:`~equigrasp.data.synthesis.pipeline.
dexterous_shard`, or :func:`~equigrasp.data.synthesis.antipodal.panda_shard` for the Panda
hand) and writes its shard atomically itself, so:

* a rerun skips every object whose shard exists (a shard that exists is complete);
* a run killed at any moment, even with SIGKILL, loses only the objects in progress (the
  rerun deletes their half-written temporary files);
* the parent rebuilds ``index.json`` from the shards after every finished object;
* ``splits.json`` (object-level train / val / test, :func:`~equigrasp.data.dataset.make_splits`)
  is written once, from the whole object list, before the first object is made.

Backends: a local process pool (``spawn``ed workers, one torch thread each) by default, Ray
tasks when ``ray_address`` is given (``"local"`` runs Ray in this machine, the tests use it).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from equigrasp.data.shards import finished_objects, shard_path, write_index, write_shard
from equigrasp.data.synthesis.config import SynthesisConfig
from equigrasp.errors import InvalidInputError
from equigrasp.eval.progress import Progress
from equigrasp.objects.sets import OBJECT_SETS, object_set


def select_objects(spec: str | Sequence[str]) -> list[str]:
    """Object ids from a spec: comma-separated items, each a set name (``household``: all of it),
    ``SET:N`` (N of the set, evenly spaced through its sorted keys, so the choice is stable) or
    an object id. Duplicates are dropped, order kept."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out: list[str] = []
    for item in (i.strip() for i in items):
        if not item:
            continue
        name, _, count = item.partition(":")
        if name in OBJECT_SETS:
            ids = sorted(object_set(name))
            if count:
                if not count.isdigit() or int(count) < 1:
                    raise InvalidInputError(f"object spec {item!r}: after ':' give a count >= 1, e.g. {name}:20")
                n = min(int(count), len(ids))
                ids = [ids[(k * len(ids)) // n] for k in range(n)]
            out += ids
        elif "/" in item:
            out.append(item)
        else:
            raise InvalidInputError(f"object spec {item!r} is neither a set ({', '.join(OBJECT_SETS)}), "
                                    "SET:N, nor an object id like primitives/sphere_r040")
    if not out:
        raise InvalidInputError(f"object spec {spec!r} selects no objects")
    return list(dict.fromkeys(out))


def synthesise_object(hand_name: str, object_id: str, out: str, config: SynthesisConfig | None,
                      seed: int, judge: str, target_passed: int | None = None, max_rounds: int = 1) -> dict:
    """One task: make the object's shard and write it; returns its index entry."""
    import torch

    torch.set_num_threads(1)
    if hand_name == "panda":
        from equigrasp.data.synthesis.antipodal import DATASET_CONFIG, panda_shard

        try:
            shard = panda_shard(object_id, DATASET_CONFIG, seed=seed, judge_preset=judge, workers=1)
        except InvalidInputError as exc:  # e.g. wider than the gripper everywhere: recorded, not retried
            shard = empty_shard(hand_name, object_id, str(exc))
    else:
        from equigrasp.data.synthesis.pipeline import dexterous_shard

        shard = dexterous_shard(hand_name, object_id, config or SynthesisConfig(), seed=seed, judge=judge,
                                target_passed=target_passed, max_rounds=max_rounds)
    write_shard(shard_path(out, object_id), shard)
    return {"object_id": object_id, "grasps": len(shard.grasp), "passed": int(shard.success.sum()),
            "seconds": shard.attrs.get("seconds", float("nan"))}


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


def run_synthesis(hand_name: str, objects: str | Sequence[str], out: str | os.PathLike, *,
                  config: SynthesisConfig | None = None, seed: int = 0, judge: str = "default",
                  target_passed: int | None = None, max_rounds: int = 1,
                  workers: int | None = None, ray_address: str | None = None,
                  info: dict | None = None, stream=None) -> dict:
    """Make the shards of every selected object not yet in ``out``; returns the index.

    Args:
        hand_name: registered hand; objects: a spec for :func:`select_objects`.
        out: the dataset folder (created).
        config: dexterous synthesis config (ignored for ``panda``).
        seed: base seed; judge: shake-test preset.
        target_passed, max_rounds: dexterous hands synthesise rounds of ``config.batch_size``
            per object until ``target_passed`` passed or ``max_rounds`` rounds ran.
        workers: local processes (default: this machine's CPUs), or Ray tasks in flight.
        ray_address: None for the local pool; ``"local"`` or a cluster address for Ray.
        info: stored in the index (what built it).
    """
    from equigrasp.hands import get_hand

    get_hand(hand_name)  # unknown names fail here, before any worker starts
    ids = select_objects(objects)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in (out / "shards").glob(".*.tmp"):  # left by a killed writer: never a finished shard
        stale.unlink(missing_ok=True)
    done = finished_objects(out)
    todo = [i for i in ids if i not in done]
    meta = {"hand": hand_name, "objects": ids, "seed": seed, "judge": judge,
            "target_passed": target_passed, "max_rounds": max_rounds,
            "synthesis": asdict(config or SynthesisConfig()) if hand_name != "panda" else None} | (info or {})
    write_index(out, meta)
    if not (out / "splits.json").exists():  # object-level splits fixed before any object is made
        from equigrasp.data.dataset import make_splits, save_splits

        save_splits(out, make_splits(ids, seed=seed))
    stream = sys.stderr if stream is None else stream
    print(f"synth {hand_name}: {len(ids)} objects, {len(ids) - len(todo)} already done, "
          f"{len(todo)} to go -> {out}", file=stream)
    args = (hand_name, str(out), config, seed, judge, target_passed, max_rounds)
    progress = Progress(len(todo), "objects", stream=stream, enabled=bool(todo))
    if ray_address is not None:
        _run_ray(todo, args, ray_address, workers, progress, out, stream)
    else:
        _run_pool(todo, args, workers or os.cpu_count() or 1, progress, out, stream)
    return write_index(out)


def _report(entry: dict, progress: Progress, out: Path, stream) -> None:
    write_index(out)
    progress()
    print(f"  {entry['object_id']}: {entry['passed']}/{entry['grasps']} passed ({entry['seconds']:.0f} s); "
          f"{progress.line()}", file=stream, flush=True)


def _run_pool(todo: list[str], args: tuple, workers: int, progress: Progress, out: Path, stream) -> None:
    if not todo:
        return
    if workers == 1:
        for object_id in todo:
            _report(synthesise_object(args[0], object_id, *args[1:]), progress, out, stream)
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=get_context("spawn")) as pool:
        pending = {pool.submit(synthesise_object, args[0], object_id, *args[1:]) for object_id in todo}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                _report(future.result(), progress, out, stream)


def _run_ray(todo: list[str], args: tuple, address: str, workers: int | None, progress: Progress,
             out: Path, stream) -> None:
    from equigrasp.sim.pool import require_ray

    ray = require_ray()
    if not ray.is_initialized():
        ray.init(address=None if address == "local" else address, include_dashboard=False,
                 logging_level="ERROR")
    remote = ray.remote(num_cpus=1)(synthesise_object)
    queue, pending = list(todo), []
    limit = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    while queue or pending:
        while queue and len(pending) < limit:
            pending.append(remote.remote(args[0], queue.pop(0), *args[1:]))
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            _report(ray.get(ref), progress, out, stream)

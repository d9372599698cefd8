"""One parallel executor: map a function over items serially, over a local process pool, or as Ray tasks.

:func:`parallel_map` is what the shake test (:mod:`equigrasp.sim.pool`) and the lift test
(:mod:`equigrasp.sim.lift`) run their grasps on. Each worker builds its state once,
``state = setup(*setup_args)`` (a simulator over a scene, say), then calls ``fn(state, item)``
for every item it gets; results come back in input order and do not depend on the backend or
on how items are split among workers, as long as ``fn`` gives the same answer for the same item.

Backends:

* ``"serial"``: in this process.
* ``"process"`` (default): a :class:`concurrent.futures.ProcessPoolExecutor`. On Linux workers
  are forked (they inherit ``setup_args`` without pickling them, and do not re-import torch);
  elsewhere, or with ``start_method="spawn"``, they are spawned and ``setup_args`` are pickled to
  each once.
* ``"ray"``: Ray tasks (``pip install 'equigrasp[distributed]'``); ``setup_args`` go to the
  object store once, items go in chunks. ``address=None`` starts or joins a local Ray instance,
  ``address="ray://host:10001"`` (or ``"auto"``) a cluster.

``fn`` and ``setup`` must be module-level functions (or classes) so that workers can find them.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from equigrasp.errors import InvalidInputError, MissingExtraError

BACKENDS = ("serial", "process", "ray")
RAY_CHUNK = 8  # items per Ray task (amortises the task overhead, ~1 ms each)


def require_ray():
    """Import ray, or raise MissingExtraError naming the ``distributed`` extra."""
    try:
        import ray
    except ImportError:
        raise MissingExtraError("the Ray backend needs ray: pip install 'equigrasp[distributed]'") from None
    return ray


def check_backend(backend: str, workers: int | None = None) -> None:
    """A clear error for an unknown backend or a worker count below 1."""
    if backend not in BACKENDS:
        raise InvalidInputError(f"backend={backend!r}; choose one of {', '.join(BACKENDS)}")
    if workers is not None and workers < 1:
        raise InvalidInputError(f"workers={workers} must be >= 1")


def parallel_map(fn: Callable[[Any, Any], Any], items: Sequence, *, setup: Callable[..., Any],
                 setup_args: tuple = (), backend: str = "process", workers: int | None = None,
                 address: str | None = None, start_method: str | None = None,
                 progress: Callable[[int, int], None] | None = None) -> list:
    """``[fn(state, item) for item in items]`` with ``state = setup(*setup_args)`` once per worker.

    Args:
        backend: ``"serial"``, ``"process"`` or ``"ray"`` (module notes).
        workers: processes (``"process"``; default: all CPUs of this machine; 1 runs serially) or
            chunks in flight (``"ray"``; default: as many as Ray schedules).
        address: Ray cluster address; None runs Ray locally.
        start_method: multiprocessing start method for ``"process"`` (default: fork on Linux,
            else spawn).
        progress: called as ``progress(done, total)`` after each finished item (once at the end
            for Ray).
    """
    check_backend(backend, workers)
    if not items:
        return []
    if backend == "ray":
        results = _ray_map(fn, items, setup, setup_args, address=address, max_in_flight=workers)
        if progress is not None:
            progress(len(results), len(results))
        return results
    workers = workers or os.cpu_count() or 1
    if backend == "serial" or workers == 1 or len(items) == 1:
        state = setup(*setup_args)
        results = []
        for item in items:
            results.append(fn(state, item))
            if progress is not None:
                progress(len(results), len(items))
        return results
    return _pool_map(fn, items, setup, setup_args, min(workers, len(items)), start_method, progress)


def _pool_map(fn, items: Sequence, setup, setup_args: tuple, workers: int, start_method: str | None,
              progress) -> list:
    method = start_method or ("fork" if sys.platform.startswith("linux") else "spawn")
    context = multiprocessing.get_context(method)
    chunk = max(1, min(8, len(items) // (4 * workers)))
    results = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker,
                             initargs=(setup, setup_args)) as pool:
        for result in pool.map(_call_in_worker, [(fn, item) for item in items], chunksize=chunk):
            results.append(result)
            if progress is not None:
                progress(len(results), len(items))
    return results


_WORKER_STATE: Any = None  # one state per worker process, set by _init_worker


def _init_worker(setup, setup_args: tuple) -> None:
    global _WORKER_STATE
    _WORKER_STATE = setup(*setup_args)


def _call_in_worker(job) -> Any:
    fn, item = job
    return fn(_WORKER_STATE, item)


def _ray_map(fn, items: Sequence, setup, setup_args: tuple, *, address: str | None,
             max_in_flight: int | None) -> list:
    ray = require_ray()
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, logging_level="ERROR")
    remote = ray.remote(num_cpus=1)(_run_chunk)
    args_ref = ray.put(setup_args)
    chunks = [list(items[i:i + RAY_CHUNK]) for i in range(0, len(items), RAY_CHUNK)]
    pending, results = {}, {}
    for index, part in enumerate(chunks):
        if max_in_flight is not None and len(pending) >= max_in_flight:
            _collect(ray, pending, results, wait_for=1)
        pending[remote.remote(fn, setup, args_ref, part)] = index
    _collect(ray, pending, results, wait_for=len(pending))
    return [r for index in range(len(chunks)) for r in results[index]]


def _collect(ray, pending: dict, results: dict, wait_for: int) -> None:
    done, _ = ray.wait(list(pending), num_returns=wait_for)
    for ref in done:
        results[pending.pop(ref)] = ray.get(ref)


def _run_chunk(fn, setup, setup_args: tuple, items: list) -> list:
    state = setup(*setup_args)
    return [fn(state, item) for item in items]

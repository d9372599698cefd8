"""One parallel executor: run a function over items serially, over a local process pool, or as Ray tasks.

The shake test (:mod:`equigrasp.sim.pool`), the lift test (:mod:`equigrasp.sim.lift`) and
synthesis (:mod:`equigrasp.data.synthesis.runner`) run their work here. Each worker builds its
state once, ``state = setup(*setup_args)`` (a simulator over a scene, say; without ``setup`` the
state is ``setup_args`` itself), then calls ``fn(state, item)`` for every item it gets. Two
ways to collect:

* :func:`parallel_map`: the results in input order (the first error raised is re-raised);
* :func:`parallel_outcomes`: one :class:`Outcome` per item as it finishes, holding its result or
  the error it raised, so a caller can record a failed item and go on with the others.

Results do not depend on the backend or on how items are split among workers, as long as ``fn``
gives the same answer for the same item. Every item runs with one torch thread: worker processes
set it once, and the serial backend sets it for the run and restores the caller's after.

Backends:

* ``"serial"``: in this process (also ``"process"`` with one worker or one chunk of items).
* ``"process"`` (default): a :class:`concurrent.futures.ProcessPoolExecutor`. Workers are forked
  on Linux by default (they inherit ``setup_args`` without pickling them and do not re-import
  torch); with ``start_method="spawn"`` (synthesis uses it; the default off Linux) they start
  afresh, with ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and ``MKL_NUM_THREADS`` of 1 unless
  set, and ``setup_args`` are pickled to each once. A worker that dies (killed, out of memory)
  fails the items it had and those still queued (``BrokenProcessPool``). A worker whose parent
  dies (killed, even by SIGKILL) exits within :data:`ORPHAN_POLL` seconds instead of working on
  for nobody (and writing files outside its run's lock).
* ``"ray"``: Ray tasks of one CPU (``pip install 'equigrasp[distributed]'``); ``setup_args`` go to
  the object store once, items go in chunks. ``address=None`` starts or joins a local Ray
  instance, ``address="ray://host:10001"`` (or ``"auto"``) a cluster.

``fn`` and ``setup`` must be module-level functions (or classes) so that workers can find them.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from equigrasp.errors import InvalidInputError, MissingExtraError, require_int

BACKENDS = ("serial", "process", "ray")
RAY_CHUNK = 8  # items per Ray task by default (amortises the task overhead, ~1 ms each)
_ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
ORPHAN_POLL = 1.0  # s: how often a pool worker checks that the process that started it is alive


@dataclass(frozen=True)
class Outcome:
    """What one item gave: ``index`` into the items, and its ``value`` or the ``error`` it raised."""

    index: int
    value: Any = None
    error: BaseException | None = None

    def result(self) -> Any:
        """The item's value, or raise its error."""
        if self.error is not None:
            raise self.error
        return self.value


class RemoteTraceback(Exception):
    """The traceback of an error raised in a worker process (the error's ``__cause__``)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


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
    if workers is not None:
        require_int(workers, "workers")


def usable_cpus() -> int:
    """The CPUs this process may run on (the default number of workers)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def parallel_map(fn: Callable[[Any, Any], Any], items: Sequence, *, setup: Callable[..., Any] | None = None,
                 setup_args: tuple = (), backend: str = "process", workers: int | None = None,
                 address: str | None = None, start_method: str | None = None, chunk: int | None = None,
                 progress: Callable[[int, int], None] | None = None) -> list:
    """``[fn(state, item) for item in items]`` with ``state = setup(*setup_args)`` once per worker.

    Arguments as :func:`parallel_outcomes`; ``progress`` is called as ``progress(done, total)``
    after each finished item. The first error an item raises (in finishing order) is raised here,
    and the items not started are dropped.
    """
    results: list = [None] * len(items)
    for done, outcome in enumerate(parallel_outcomes(fn, items, setup=setup, setup_args=setup_args,
                                                     backend=backend, workers=workers, address=address,
                                                     start_method=start_method, chunk=chunk), start=1):
        results[outcome.index] = outcome.result()
        if progress is not None:
            progress(done, len(items))
    return results


def parallel_outcomes(fn: Callable[[Any, Any], Any], items: Sequence, *, setup: Callable[..., Any] | None = None,
                      setup_args: tuple = (), backend: str = "process", workers: int | None = None,
                      address: str | None = None, start_method: str | None = None,
                      chunk: int | None = None) -> Iterator[Outcome]:
    """One :class:`Outcome` per item of ``items``, in the order they finish (within a chunk, in
    input order); an item's error is its outcome's, the other items go on.

    Args:
        fn: ``fn(state, item)``, module-level. setup: ``setup(*setup_args)`` builds a worker's
            state once (None: the state is ``setup_args``).
        backend: ``"serial"``, ``"process"`` or ``"ray"`` (module notes).
        workers: processes (``"process"``; default: the CPUs this process may use) or chunks in
            flight (``"ray"``; default: the cluster's CPUs).
        address: Ray cluster address; None runs Ray locally.
        start_method: multiprocessing start method for ``"process"`` (default: fork on Linux,
            else spawn).
        chunk: items per task (default: up to 8 for the process pool, with at least 4 tasks per
            worker, and 8 for Ray; give 1 for long items).
    """
    check_backend(backend, workers)
    if chunk is not None:
        require_int(chunk, "chunk")
    if not items:
        return
    if backend == "ray":
        yield from _ray_outcomes(fn, items, setup, setup_args, address, workers, chunk or RAY_CHUNK)
        return
    workers = workers or usable_cpus()
    chunk = chunk or max(1, min(8, len(items) // (4 * workers)))
    parts = [range(i, min(i + chunk, len(items))) for i in range(0, len(items), chunk)]
    if backend == "serial" or workers == 1 or len(parts) == 1:
        yield from _serial_outcomes(fn, items, setup, setup_args)
        return
    yield from _pool_outcomes(fn, items, parts, setup, setup_args, min(workers, len(parts)), start_method)


def _serial_outcomes(fn, items: Sequence, setup, setup_args: tuple) -> Iterator[Outcome]:
    with _one_torch_thread():
        state = _state(setup, setup_args)
        for index, item in enumerate(items):
            try:
                value = fn(state, item)
            except Exception as exc:  # noqa: BLE001 - the item's outcome
                yield Outcome(index, error=exc)
            else:
                yield Outcome(index, value)


def _pool_outcomes(fn, items: Sequence, parts: list[range], setup, setup_args: tuple, workers: int,
                   start_method: str | None) -> Iterator[Outcome]:
    method = start_method or ("fork" if sys.platform.startswith("linux") else "spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(method),
                               initializer=_init_worker, initargs=(setup, setup_args))
    try:
        with _one_thread_environment(method != "fork"):  # workers start as tasks are submitted
            pending = {pool.submit(_run_part, fn, [items[i] for i in part]): part for part in parts}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                yield from _part_outcomes(pending.pop(future), future.result)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _ray_outcomes(fn, items: Sequence, setup, setup_args: tuple, address: str | None, workers: int | None,
                  chunk: int) -> Iterator[Outcome]:
    ray = require_ray()
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, logging_level="ERROR")
    remote = ray.remote(num_cpus=1)(_run_ray_part)
    args_ref = ray.put(setup_args)
    queue = [range(i, min(i + chunk, len(items))) for i in range(0, len(items), chunk)]
    limit = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    pending: dict = {}
    while queue or pending:
        while queue and len(pending) < limit:
            part = queue.pop(0)
            pending[remote.remote(fn, setup, args_ref, [items[i] for i in part])] = part
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            yield from _part_outcomes(pending.pop(ref), lambda r=ref: ray.get(r))


def _part_outcomes(part: range, result: Callable[[], list]) -> Iterator[Outcome]:
    """The outcomes of one task's items; a task that failed as a whole (a dead worker) fails each."""
    try:
        values = result()
    except Exception as exc:  # noqa: BLE001 - every item of the task gets the error
        yield from (Outcome(index, error=exc) for index in part)
        return
    for index, (ok, value) in zip(part, values, strict=True):
        if ok:
            yield Outcome(index, value)
        else:
            error, text = value
            error.__cause__ = RemoteTraceback(text)
            yield Outcome(index, error=error)


_WORKER_STATE: Any = None  # one state per worker process, set by _init_worker


def _init_worker(setup, setup_args: tuple) -> None:
    global _WORKER_STATE
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    _set_torch_threads(1)
    _WORKER_STATE = _state(setup, setup_args)


def _exit_with_parent(parent: int) -> None:
    """End this worker once its parent is gone (it is then re-parented: ``getppid`` changes)."""
    while os.getppid() == parent:
        time.sleep(ORPHAN_POLL)
    os._exit(1)


def _run_part(fn, items: list) -> list:
    return _each(fn, _WORKER_STATE, items)


def _run_ray_part(fn, setup, setup_args: tuple, items: list) -> list:
    _set_torch_threads(1)
    return _each(fn, _state(setup, setup_args), items)


def _each(fn, state, items: list) -> list[tuple[bool, Any]]:
    """``(True, value)`` or ``(False, (error, traceback text))`` per item."""
    out = []
    for item in items:
        try:
            out.append((True, fn(state, item)))
        except Exception as exc:  # noqa: BLE001 - sent back as the item's outcome
            out.append((False, (exc, traceback.format_exc())))
    return out


def _state(setup, setup_args: tuple):
    return setup_args if setup is None else setup(*setup_args)


def _set_torch_threads(count: int) -> None:
    """Set torch's intra-op threads in a worker (if it loaded torch)."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != count:
        torch.set_num_threads(count)


@contextlib.contextmanager
def _one_torch_thread():
    """One torch thread in this process for the block; the caller's count after."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@contextlib.contextmanager
def _one_thread_environment(enabled: bool):
    """Thread-count variables of 1 (unless set) while workers start afresh; the caller's after."""
    added = [name for name in _ONE_THREAD if enabled and name not in os.environ]
    os.environ.update({name: "1" for name in added})
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)

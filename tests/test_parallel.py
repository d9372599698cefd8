"""The one parallel executor: the same results in input order on every backend, per-item errors,
one torch thread per item, dead workers and bad settings."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.parallel import RemoteTraceback, parallel_map, parallel_outcomes


def _offset(base: int) -> dict:
    return {"base": base, "pid": os.getpid()}


def _add(state: dict, item: int) -> tuple[int, int]:
    if item < 0:
        raise ValueError(f"negative item {item}")
    return state["base"] + item, torch.get_num_threads()


def _shared(args: tuple, item: int) -> int:
    return args[0] * item


def _die(state, item: int) -> int:
    if item == 3:
        os._exit(1)  # a worker killed mid-task
    return item


@pytest.mark.parametrize("backend, start_method", [("serial", None), ("process", "fork"), ("process", "spawn")])
def test_every_backend_gives_the_results_in_input_order(backend, start_method):
    seen = []
    results = parallel_map(_add, list(range(20)), setup=_offset, setup_args=(100,), backend=backend, workers=2,
                           start_method=start_method, progress=lambda done, total: seen.append((done, total)))
    assert [value for value, _ in results] == list(range(100, 120))
    assert all(threads == 1 for _, threads in results)  # one torch thread per item
    assert seen == [(k, 20) for k in range(1, 21)]
    assert parallel_map(_shared, [1, 2, 3], setup_args=(10,), workers=2, chunk=1) == [10, 20, 30]  # no setup
    assert parallel_map(_add, [], setup=_offset) == []


def test_the_serial_backend_restores_the_callers_torch_threads():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        assert parallel_map(_add, [1], setup=_offset, setup_args=(0,), backend="serial") == [(1, 1)]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("backend", ["serial", "process"])
def test_an_item_that_raises_is_its_outcome_and_the_others_finish(backend):
    items = [1, -2, 3, -4, 5]
    outcomes = list(parallel_outcomes(_add, items, setup=_offset, setup_args=(0,), backend=backend, workers=2,
                                      chunk=2))
    assert sorted(o.index for o in outcomes) == list(range(5))
    by_index = {o.index: o for o in outcomes}
    assert [by_index[i].result()[0] for i in (0, 2, 4)] == [1, 3, 5]
    for i in (1, 3):
        with pytest.raises(ValueError, match=f"negative item {items[i]}"):
            by_index[i].result()
    if backend == "process":  # the worker's traceback travels with the error
        assert isinstance(by_index[1].error.__cause__, RemoteTraceback)
        assert "_add" in str(by_index[1].error.__cause__)
    with pytest.raises(ValueError, match="negative item"):
        parallel_map(_add, items, setup=_offset, setup_args=(0,), backend=backend, workers=2)


def test_a_dead_worker_fails_its_items_without_hanging():
    outcomes = list(parallel_outcomes(_die, list(range(6)), backend="process", workers=2, chunk=1,
                                      start_method="fork"))
    assert sorted(o.index for o in outcomes) == list(range(6))
    failed = [o for o in outcomes if o.error is not None]
    assert 3 in {o.index for o in failed}
    assert all("BrokenProcessPool" in type(o.error).__name__ for o in failed)


def test_bad_settings_are_refused():
    for kwargs, match in [({"backend": "threads"}, "backend"), ({"workers": 0}, "workers must be an integer >= 1"),
                          ({"chunk": 0}, "chunk must be an integer >= 1")]:
        with pytest.raises(InvalidInputError, match=match):
            parallel_map(_add, [1], setup=_offset, setup_args=(0,), **kwargs)


SLEEPER = '''
import os, sys, time
from pathlib import Path
from equigrasp.parallel import parallel_map

def sleep_here(folder, item):
    Path(folder, f"{os.getpid()}.pid").write_text("")
    time.sleep(120)

if __name__ == "__main__":
    parallel_map(sleep_here, [0, 1], setup_args=sys.argv[1], workers=2, chunk=1, start_method="spawn")
'''


@pytest.mark.parametrize("signal_name", ["SIGTERM", "SIGKILL"])
def test_workers_exit_when_the_process_that_started_them_is_killed(tmp_path, signal_name):
    script = tmp_path / "sleeper.py"
    script.write_text(SLEEPER)
    folder = tmp_path / "pids"
    folder.mkdir()
    parent = subprocess.Popen([sys.executable, str(script), str(folder)])
    deadline = time.monotonic() + 60
    while len(list(folder.glob("*.pid"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    workers = [int(p.stem) for p in folder.glob("*.pid")]
    assert len(workers) == 2, "the workers did not start"
    parent.send_signal(getattr(signal, signal_name))
    parent.wait(timeout=30)

    def alive(pid):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return not Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z"

    deadline = time.monotonic() + 10
    while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(alive(pid) for pid in workers), "workers kept running after their parent died"

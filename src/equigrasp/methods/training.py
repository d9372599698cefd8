"""One training loop for every method: resumable, logged, deterministic, DDP-ready.

>>> fit(model, dataset, TrainConfig(steps=2000, batch_size=64), "runs/geodexgrasp", collate_fn=collate_grasps)

* **The model** is anything with ``loss(batch) -> (loss, logs)`` (a :class:`GraspGenerator`).
  Each batch carries ``batch["generator"]``, a :class:`torch.Generator` seeded from (seed,
  step, rank): the model draws its noise, timesteps and queries from it, so a run is
  reproducible and a resumed run draws what the uninterrupted run would have drawn.
* **Data order** is a function of (seed, epoch): epoch e shuffles the dataset with a generator
  seeded ``seed + e``; rank r of W takes every W-th index. Step s is batch ``s % steps_per_epoch``
  of epoch ``s // steps_per_epoch``, so resuming at step s needs no other state. Datasets
  with ``set_epoch`` (augmentation) are told the epoch.
* **Checkpoints** ``OUT/checkpoints/step-XXXXXXXX/`` hold ``model.safetensors`` and
  ``optimizer.safetensors`` (tensors; the rest of the optimizer state in the file's metadata);
  ``OUT/checkpoints/latest.json`` names the newest complete one and is replaced atomically after
  it is written, so a run killed at any moment resumes from its last checkpoint; the temporary
  files a killed write leaves are removed when the run starts or resumes. No pickle.
* **Log** ``OUT/log.csv``: long format ``step,epoch,name,value`` (loss terms, ``lr``,
  ``seconds``); a resumed run drops rows past its checkpoint first.
* **Model selection** (optional): ``validate()`` -> terms, run at every checkpoint (rank 0),
  logged as ``val/NAME``; with ``select=NAME`` the weights with the lowest value so far are kept
  in ``OUT/best/model.safetensors`` (``OUT/best/best.json`` names the step), written before the
  checkpoint so a resumed run recomputes nothing it skipped. :func:`load_best` reads them back.
* **DDP**: launched by ``torchrun`` (``WORLD_SIZE`` > 1), the process group is gloo on CPU,
  gradients are averaged by :class:`~torch.nn.parallel.DistributedDataParallel`, rank 0 writes
  the log and checkpoints.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from equigrasp._io import atomic_path, atomic_write, remove_temporaries
from equigrasp.errors import InvalidInputError, require, require_int

LATEST = "latest.json"
BEST = "best"


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (Adam/AdamW).

    Args:
        steps: total optimiser steps (a resumed run stops at the same total).
        batch_size: items per step per process.
        lr, weight_decay: AdamW settings.
        lr_gamma, lr_step: step decay, ``lr * lr_gamma ** (step // lr_step)`` (lr_step 0: constant),
            never below ``min_lr``.
        grad_clip_value: clip every gradient element to [-v, v] (GeoDexGrasp Table 7 uses 0.1).
        grad_clip_norm: clip the global gradient norm.
        seed: data order and the per-step generators.
        log_every, checkpoint_every: in steps.
    """

    steps: int = 1000
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.0
    lr_gamma: float = 1.0
    lr_step: int = 0
    min_lr: float = 0.0
    grad_clip_value: float | None = None
    grad_clip_norm: float | None = None
    seed: int = 0
    log_every: int = 10
    checkpoint_every: int = 100

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "log_every", "checkpoint_every"):
            require_int(getattr(self, name), f"TrainConfig.{name}")
        require(self.lr > 0 and self.weight_decay >= 0 and 0 < self.lr_gamma <= 1 and self.lr_step >= 0
                and self.min_lr >= 0, f"TrainConfig needs lr > 0, weight_decay >= 0, 0 < lr_gamma <= 1, "
                f"lr_step >= 0, min_lr >= 0; got {self}")
        for name in ("grad_clip_value", "grad_clip_norm"):
            value = getattr(self, name)
            require(value is None or value > 0, f"TrainConfig.{name} must be > 0 or None, got {value}")
        require_int(self.seed, "TrainConfig.seed", 0)

    def lr_at(self, step: int) -> float:
        """Learning rate of optimiser step ``step`` (0-based)."""
        decays = step // self.lr_step if self.lr_step else 0
        return max(self.min_lr, self.lr * self.lr_gamma ** decays)


def fit(model: torch.nn.Module, dataset, config: TrainConfig, out: str | os.PathLike, *,
        collate_fn: Callable, parameters: Iterable[torch.nn.Parameter] | None = None,
        log: Callable[[str], None] | None = print, batch_extra: dict | None = None,
        validate: Callable[[], dict[str, float]] | None = None, select: str | None = None) -> dict[str, float]:
    """Train ``model`` on ``dataset`` until ``config.steps``, resuming from ``out`` if it holds a
    checkpoint; returns the last logged terms.

    Args:
        parameters: what to optimise (default: every parameter with ``requires_grad``).
        log: called with one progress line every ``log_every`` steps (rank 0 only); None: silent.
        batch_extra: added to every batch (e.g. ``{"stage": "rotation"}``). The trainer also
            adds ``generator`` and ``step`` (0-based).
        validate: called (model in eval mode, no grad) at every checkpoint; returns terms to log
            as ``val/NAME``. It must be deterministic (fixed items and seeds).
        select: a key of ``validate``'s terms (lower is better): keep the best weights in ``OUT/best``.
    """
    require(select is None or validate is not None, "select needs a validate function")
    rank, world = _distributed()
    out = Path(out)
    n = len(dataset)
    steps_per_epoch = n // (config.batch_size * world)
    require(steps_per_epoch >= 1, f"the dataset has {n} items, fewer than one batch of "
            f"{config.batch_size} x {world} processes; lower --batch-size")
    params = [p for p in (model.parameters() if parameters is None else parameters) if p.requires_grad]
    require(params, "nothing to train: no parameter requires a gradient")
    optimizer = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    start = load_checkpoint(out, model, optimizer)
    step_module = _LossModule(model)
    if world > 1:
        step_module = torch.nn.parallel.DistributedDataParallel(step_module, find_unused_parameters=True)
    settings = asdict(config) | {"world_size": world}
    if start > 0:
        _check_same_run(out, settings)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        for folder in (out, out / "checkpoints", *(out / "checkpoints").glob("step-*"), out / BEST):
            remove_temporaries(folder)  # what a killed write left (only rank 0 writes here)
        _truncate_log(out / "log.csv", start)
        with atomic_write(out / "train_config.json", "w") as f:
            json.dump(settings, f, indent=2)
    logs: dict[str, float] = {}
    tick, last_logged = time.perf_counter(), start
    for step in range(start, config.steps):
        epoch, offset = divmod(step, steps_per_epoch)
        batch = _batch(dataset, collate_fn, config, epoch, offset, rank, world)
        batch.update(batch_extra or {})
        batch["generator"] = torch.Generator().manual_seed(_step_seed(config.seed, step, rank))
        batch["step"] = step
        for group in optimizer.param_groups:
            group["lr"] = config.lr_at(step)
        model.train()
        loss, terms = step_module(batch)
        if not torch.isfinite(loss):
            raise InvalidInputError(f"step {step}: the loss is {loss.item()} ({terms}); lower the learning rate "
                                    "or check the data")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip_value is not None:
            torch.nn.utils.clip_grad_value_(params, config.grad_clip_value)
        if config.grad_clip_norm is not None:
            torch.nn.utils.clip_grad_norm_(params, config.grad_clip_norm)
        optimizer.step()
        done = step + 1
        if rank == 0 and (done % config.log_every == 0 or done == config.steps):
            seconds = (time.perf_counter() - tick) / (done - last_logged)
            logs = {"loss": float(loss.detach()), **terms, "lr": config.lr_at(step),
                    "seconds_per_step": seconds}
            _append_log(out / "log.csv", done, epoch, logs)
            if log is not None:
                eta = round(seconds * (config.steps - done))
                log(f"step {done}/{config.steps} epoch {epoch} " + " ".join(f"{k} {v:.4g}" for k, v in logs.items())
                    + f" eta {eta // 60}:{eta % 60:02d}")
            tick, last_logged = time.perf_counter(), done
        if rank == 0 and (done % config.checkpoint_every == 0 or done == config.steps):
            if validate is not None:
                _validate(out, model, validate, select, done, epoch, log)
            save_checkpoint(out, model, optimizer, done)
    if world > 1:
        torch.distributed.barrier()
    return logs


def _validate(out: Path, model: torch.nn.Module, validate: Callable, select: str | None, step: int, epoch: int,
              log: Callable[[str], None] | None) -> None:
    model.eval()
    with torch.no_grad():
        terms = validate()
    require(select is None or select in terms, f"select={select!r} is not among the validation terms {sorted(terms)}")
    _append_log(out / "log.csv", step, epoch, {f"val/{k}": v for k, v in terms.items()})
    if log is not None:
        log(f"step {step} validation " + " ".join(f"{k} {v:.4g}" for k, v in terms.items()))
    if select is None:
        return
    value = float(terms[select])
    best = read_best(out)
    if best is None or value < best["value"]:
        folder = out / BEST
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(folder / "model.safetensors") as tmp:
            save_file(_contiguous(model.state_dict()), str(tmp), metadata={"step": str(step)})
        with atomic_write(folder / "best.json", "w") as f:
            json.dump({"step": step, "name": select, "value": value}, f)


def read_best(out: str | os.PathLike) -> dict | None:
    """``{"step", "name", "value"}`` of the weights in ``out/best``, None when there are none."""
    path = Path(out) / BEST / "best.json"
    return json.loads(path.read_text()) if path.is_file() else None


def load_best(out: str | os.PathLike, model: torch.nn.Module) -> dict | None:
    """Load the selected weights of a :func:`fit` run with ``select`` into ``model``; returns
    :func:`read_best`'s record, or None (model untouched) when the run kept none."""
    best = read_best(out)
    if best is not None:
        model.load_state_dict(load_file(str(Path(out) / BEST / "model.safetensors")))
    return best


# What a resumed run may change: how long it runs and how often it reports.
_FREE_SETTINGS = ("steps", "log_every", "checkpoint_every")


def _check_same_run(out: Path, settings: dict) -> None:
    """A resumed run must draw the same batches and noise as the run it continues."""
    path = out / "train_config.json"
    if not path.is_file():
        return
    old = json.loads(path.read_text())
    changed = sorted(k for k in set(old) | set(settings) if k not in _FREE_SETTINGS and old.get(k) != settings.get(k))
    if changed:
        diff = ", ".join(f"{k}: {old.get(k)!r} -> {settings.get(k)!r}" for k in changed)
        raise InvalidInputError(f"{out} holds a run with other settings ({diff}); resume with the same "
                                "settings (only --steps may grow), or choose a new --out")


class _LossModule(torch.nn.Module):
    """``forward(batch) = model.loss(batch)``: what DDP wraps (it hooks ``forward``)."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, batch):
        return self.model.loss(batch)


def _distributed() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("gloo")
    if world > 1:
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


def _step_seed(seed: int, step: int, rank: int) -> int:
    return (seed * 1_000_003 + step * 1009 + rank) % (2**63)


def _batch(dataset, collate_fn: Callable, config: TrainConfig, epoch: int, offset: int, rank: int, world: int):
    if hasattr(dataset, "set_epoch"):
        dataset.set_epoch(epoch)
    order = torch.randperm(len(dataset), generator=torch.Generator().manual_seed(config.seed + epoch))
    mine = order[rank::world]
    index = mine[offset * config.batch_size:(offset + 1) * config.batch_size]
    return collate_fn([dataset[int(i)] for i in index])


# -------------------------------------------------------------------------- checkpoints
def save_checkpoint(out: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, step: int) -> Path:
    """Write ``out/checkpoints/step-XXXXXXXX/`` and then point ``latest.json`` at it; older
    checkpoints are removed once the new one is in place."""
    root = Path(out) / "checkpoints"
    folder = root / f"step-{step:08d}"
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_path(folder / "model.safetensors") as tmp:
        save_file(_contiguous(model.state_dict()), str(tmp), metadata={"step": str(step)})
    tensors, meta = _flatten_optimizer(optimizer.state_dict())
    with atomic_path(folder / "optimizer.safetensors") as tmp:
        save_file(tensors, str(tmp), metadata={"step": str(step), "optimizer": json.dumps(meta)})
    with atomic_write(root / LATEST, "w") as f:
        json.dump({"step": step, "folder": folder.name}, f)
    for old in root.glob("step-*"):
        if old != folder and old.is_dir():
            for file in old.iterdir():
                file.unlink()
            old.rmdir()
    return folder


def load_checkpoint(out: str | os.PathLike, model: torch.nn.Module,
                    optimizer: torch.optim.Optimizer | None = None) -> int:
    """Load the newest checkpoint under ``out`` into ``model`` (and ``optimizer``); returns its
    step, 0 when there is none."""
    root = Path(out) / "checkpoints"
    if not (root / LATEST).is_file():
        return 0
    try:
        latest = json.loads((root / LATEST).read_text())
        folder = root / latest["folder"]
        model.load_state_dict(load_file(str(folder / "model.safetensors")))
        if optimizer is not None:
            from safetensors import safe_open

            with safe_open(str(folder / "optimizer.safetensors"), "pt") as f:
                meta = json.loads(f.metadata()["optimizer"])
                tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open has no items()
            optimizer.load_state_dict(_unflatten_optimizer(tensors, meta))
        return int(latest["step"])
    except (OSError, KeyError, ValueError, RuntimeError, SafetensorError) as exc:
        raise InvalidInputError(f"cannot resume from {root}: {type(exc).__name__}: {exc}; delete the folder "
                                "to start again, or choose a new --out") from None


def _contiguous(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().contiguous().clone() for k, v in state.items()}


def _flatten_optimizer(state: dict) -> tuple[dict[str, torch.Tensor], dict]:
    tensors, scalars = {}, {}
    for pid, entry in state["state"].items():
        for name, value in entry.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{pid}.{name}"] = value.detach().contiguous().clone()
            else:
                scalars[f"{pid}.{name}"] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], meta: dict) -> dict:
    state: dict[int, dict] = {}
    for key, value in list(tensors.items()) + list(meta["scalars"].items()):
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = value
    return {"state": state, "param_groups": meta["param_groups"]}


# ---------------------------------------------------------------------------------- log
def _append_log(path: Path, step: int, epoch: int, terms: dict[str, float]) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(["step", "epoch", "name", "value"])
        for name, value in terms.items():
            writer.writerow([step, epoch, name, f"{float(value):.6g}"])


def _truncate_log(path: Path, step: int) -> None:
    """Drop rows logged after ``step`` (a killed run logged past its last checkpoint)."""
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    kept = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= step]
    with atomic_write(path, "w") as f:
        csv.writer(f).writerows(kept)


def read_log(path: str | os.PathLike) -> dict[str, list[tuple[int, float]]]:
    """``log.csv`` as name -> [(step, value), ...]."""
    out: dict[str, list[tuple[int, float]]] = {}
    with open(path, newline="") as f:
        for row in list(csv.reader(f))[1:]:
            out.setdefault(row[2], []).append((int(row[0]), float(row[3])))
    return out

"""What ``equigrasp pretrain`` and ``equigrasp train`` share: the optimiser flags (built from
:class:`~equigrasp.methods.training.TrainConfig`), ``--threads``, ``--config FILE.json``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from equigrasp.cli._config import add_config_arguments, config_values
from equigrasp.errors import InvalidInputError

TRAIN_HELP = {
    "steps": "optimiser steps",
    "batch_size": "items per step per process",
    "lr": "AdamW learning rate",
    "weight_decay": "AdamW weight decay",
    "lr_gamma": "step decay factor of the learning rate (1: none)",
    "lr_step": "steps between decays (0: none)",
    "min_lr": "the learning rate never decays below this",
    "grad_clip_value": "clip gradient elements to [-v, v] (None: no clipping)",
    "grad_clip_norm": "clip the gradient's global norm (None: no clipping)",
    "seed": "data order and noise draws",
    "log_every": "steps between log lines",
    "checkpoint_every": "steps between checkpoints",
}
ALIASES = {"grad_clip_value": ("--grad-clip",)}  # its name before the flags were built from TrainConfig


def add_training_arguments(parser: argparse.ArgumentParser, *, steps: bool) -> None:
    """The TrainConfig flags (``--steps`` only when ``steps``), ``--threads`` and ``--config``."""
    from equigrasp.methods.training import TrainConfig

    add_config_arguments(parser, TrainConfig, help=TRAIN_HELP, skip=() if steps else ("steps",), aliases=ALIASES)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--config", default=None, help="JSON file of config fields (others keep their defaults)")


def train_config(args: argparse.Namespace):
    """The :class:`~equigrasp.methods.training.TrainConfig` of the parsed flags."""
    from equigrasp.methods.training import TrainConfig

    return TrainConfig(**config_values(args, TrainConfig))


def read_json(path: str | None) -> dict:
    """The fields of a ``--config`` file ({} without one)."""
    if path is None:
        return {}
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"cannot read the config {path}: {exc}") from None
    if not isinstance(data, dict):
        raise InvalidInputError(f"{path} must hold a JSON object of config fields")
    return data


def set_threads(args: argparse.Namespace) -> None:
    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)

"""``equigrasp pretrain`` and ``equigrasp train METHOD``: argument parsing over the config dataclasses.

A ``--config FILE.json`` holds any fields of the method's config (the rest keep their
defaults); training settings are flags (:class:`~equigrasp.methods.training.TrainConfig`).
Both commands resume from their ``--out`` folder when rerun with the same arguments, and run
under ``torchrun`` as DDP (gloo) unchanged.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from equigrasp.errors import InvalidInputError

TRAINABLE = ("geodexgrasp", "evaluator")


def _read_json(path: str | None) -> dict:
    if path is None:
        return {}
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"cannot read the config {path}: {exc}") from None
    if not isinstance(data, dict):
        raise InvalidInputError(f"{path} must hold a JSON object of config fields")
    return data


def _train_config(args: argparse.Namespace, steps: int):
    from equigrasp.methods.training import TrainConfig

    return TrainConfig(steps=max(1, steps), batch_size=args.batch_size, lr=args.lr, weight_decay=args.weight_decay,
                       lr_gamma=args.lr_gamma, lr_step=args.lr_step, grad_clip_value=args.grad_clip,
                       seed=args.seed, log_every=args.log_every, checkpoint_every=args.checkpoint_every)


def _threads(args: argparse.Namespace) -> None:
    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)


def _pretrain(args: argparse.Namespace) -> int:
    from equigrasp.data.dataset import load_splits
    from equigrasp.data.synthesis.runner import select_objects
    from equigrasp.methods.geodexgrasp.train import pretrain
    from equigrasp.models.pretrain import PretrainConfig

    _threads(args)
    ids = select_objects(args.objects)
    held_out: set[str] = set()
    for folder in args.exclude_test_of:
        held_out |= set(load_splits(folder).get("test", []))
    kept = [i for i in ids if i not in held_out]
    if not kept:
        raise InvalidInputError("every selected object is a test object of an excluded dataset")
    print(f"pretrain: {len(kept)} objects ({len(ids) - len(kept)} test objects left out) -> {args.out}")
    config = PretrainConfig(**_read_json(args.config))
    pretrain(kept, args.out, config, _train_config(args, args.steps), num_points=args.points)
    if os.environ.get("RANK", "0") == "0":  # torchrun: one line per run, not per process
        print(f"wrote {args.out}/encoder.json and encoder.safetensors")
    return 0


def _train(args: argparse.Namespace) -> int:
    from equigrasp.data.augment import Augmentation
    from equigrasp.methods.geodexgrasp.config import GeoDexGraspConfig
    from equigrasp.methods.geodexgrasp.train import train_geodexgrasp

    _threads(args)
    if args.method not in TRAINABLE:
        raise InvalidInputError(f"unknown method {args.method!r}; trainable: {', '.join(TRAINABLE)}")
    if args.method == "evaluator":
        return _train_evaluator(args)
    if "," in args.data:
        raise InvalidInputError(f"{args.method} trains on one dataset folder, got --data {args.data}")
    overrides = _read_json(args.config)
    if args.hand is not None:
        overrides["hand"] = args.hand
    config = GeoDexGraspConfig.from_dict(overrides)
    steps = {"rotation": args.steps_rotation, "pose": args.steps_pose, "joint": args.steps_joint}
    log = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else print
    model = train_geodexgrasp(args.data, args.out, config, _train_config(args, max(steps.values())), steps,
                              encoder=args.encoder, val_split=None if args.val_split == "none" else args.val_split,
                              augment=Augmentation(rotation=True) if args.augment == "rotation" else None,
                              grasp_fraction=args.grasp_fraction, log=log)
    params = sum(p.numel() for p in model.parameters())
    if os.environ.get("RANK", "0") == "0":
        if args.json:
            print(json.dumps({"model": f"{args.out}/model", "method": args.method, "hand": config.hand,
                              "parameters": params, "steps": steps}))
        else:
            print(f"wrote {args.out}/model ({params:,} parameters)")
    return 0


def _train_evaluator(args: argparse.Namespace) -> int:
    """``equigrasp train evaluator --data A,B --out RUN``: the shared grasp evaluator on labelled grasps."""
    from equigrasp.methods.evaluator_training import train_evaluator
    from equigrasp.models.evaluator import EvaluatorConfig

    ignored = [flag for flag, value, default in (("--encoder", args.encoder, None), ("--augment", args.augment, "none"),
                                                 ("--grasp-fraction", args.grasp_fraction, 1.0))
               if value != default]
    if ignored:
        raise InvalidInputError(f"{', '.join(ignored)} {'is' if len(ignored) == 1 else 'are'} for geodexgrasp, not "
                                "the evaluator (it reads the grasps in their wrist frame: no encoder, no augmentation)")
    overrides = _read_json(args.config)
    if args.hand is not None:
        overrides["hand"] = args.hand
    config = EvaluatorConfig.from_dict(overrides)
    folders = [d for d in args.data.split(",") if d]
    log = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else print
    model = train_evaluator(folders, args.out, config, _train_config(args, args.steps_evaluator),
                            val_split=None if args.val_split == "none" else args.val_split, log=log)
    params = sum(p.numel() for p in model.parameters())
    if os.environ.get("RANK", "0") == "0":
        if args.json:
            print(json.dumps({"model": f"{args.out}/model", "method": "evaluator", "hand": config.hand,
                              "parameters": params, "steps": args.steps_evaluator}))
        else:
            print(f"wrote {args.out}/model ({params:,} parameters)")
    return 0


def _common(p: argparse.ArgumentParser, steps: bool) -> None:
    if steps:
        p.add_argument("--steps", type=int, default=2000, help="optimiser steps (2000)")
    p.add_argument("--batch-size", type=int, default=64, help="items per step per process (64)")
    p.add_argument("--lr", type=float, default=1e-3, help="AdamW learning rate (1e-3)")
    p.add_argument("--weight-decay", type=float, default=0.0, help="AdamW weight decay (0)")
    p.add_argument("--lr-gamma", type=float, default=1.0, help="step decay factor of the learning rate (1: none)")
    p.add_argument("--lr-step", type=int, default=0, help="steps between decays (0: none)")
    p.add_argument("--grad-clip", type=float, default=None, help="clip gradient elements to [-v, v]")
    p.add_argument("--seed", type=int, default=0, help="data order and noise draws (0)")
    p.add_argument("--log-every", type=int, default=10, help="steps between log lines (10)")
    p.add_argument("--checkpoint-every", type=int, default=100, help="steps between checkpoints (100)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument("--config", default=None, help="JSON file of config fields (others keep their defaults)")


def add_parsers(sub) -> None:
    """Register ``pretrain`` and ``train`` on the CLI's subparsers."""
    p = sub.add_parser("pretrain", help="pre-train the SIM(3) encoder (disentangled Chamfer) on object clouds")
    p.add_argument("--objects", required=True, help="object ids, set names or SET:N (as for synth)")
    p.add_argument("--exclude-test-of", action="append", default=[], metavar="DATASET",
                   help="leave out the test objects of this dataset folder (repeatable)")
    p.add_argument("--points", type=int, default=2048, help="points per object cloud (2048)")
    p.add_argument("--out", required=True, help="encoder folder (resumes if it holds a checkpoint)")
    _common(p, steps=True)
    p.set_defaults(run=_pretrain)

    p = sub.add_parser("train", help="train a method on a dataset folder (resumable, torchrun-launchable)")
    p.add_argument("method", help=f"method: {', '.join(TRAINABLE)}")
    p.add_argument("--data", required=True, help="dataset folder (made by `equigrasp synth`); the evaluator takes "
                                                 "several, comma-separated")
    p.add_argument("--out", required=True, help="run folder (resumes if it holds checkpoints)")
    p.add_argument("--hand", default=None, help="hand (default: the config's, shadow)")
    p.add_argument("--encoder", default=None, help="pre-trained encoder folder (frozen); default: train it too")
    p.add_argument("--steps-rotation", type=int, default=1000, help="stage 2 (IPDF) steps (1000)")
    p.add_argument("--steps-pose", type=int, default=1000, help="stage 3 (diffusion) steps (1000)")
    p.add_argument("--steps-joint", type=int, default=0, help="joint fine-tuning steps (0)")
    p.add_argument("--steps-evaluator", type=int, default=4000, help="evaluator steps (4000)")
    p.add_argument("--augment", choices=("none", "rotation"), default="none",
                   help="random SO(3) rotation of every training item ('rotation': what the coupled baseline "
                        "needs; the equivariant model gains nothing) (none)")
    p.add_argument("--grasp-fraction", type=float, default=1.0,
                   help="train on this fraction of each object's grasps, a fixed nested subset (1)")
    p.add_argument("--val-split", default="val",
                   help="split whose loss is checked at every checkpoint; each stage keeps its best weights "
                        "('none': keep the last step) (val)")
    _common(p, steps=False)
    p.add_argument("--json", action="store_true", help="progress on stderr, one JSON summary on stdout")
    p.set_defaults(run=_train)


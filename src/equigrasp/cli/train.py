"""``equigrasp train METHOD``: train a registered method (:mod:`equigrasp.methods.registry`).

Every method with a train entry gets a subcommand with the shared flags (``--data``, ``--out``,
``--hand``, ``--val-split``, the optimiser flags of :class:`~equigrasp.methods.training.TrainConfig`,
``--config FILE.json`` with fields of the method's config) and the flags the method declares
itself. Resumes from its ``--out`` folder when rerun with the same arguments, and runs under
``torchrun`` as DDP (gloo) unchanged.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from equigrasp.cli._training import add_training_arguments, read_json, set_threads, train_config


def run(args: argparse.Namespace) -> int:
    from equigrasp.methods.config_types import check_config_types
    from equigrasp.methods.registry import get_method

    spec = get_method(args.method)
    set_threads(args)
    overrides = read_json(args.config)
    if args.hand is not None:
        overrides["hand"] = args.hand
    check_config_types(spec.config, overrides, args.config or "--config")
    config = spec.config.from_dict(overrides)
    options = {dest: getattr(args, dest) for dest in args.method_options}
    options["val_split"] = None if args.val_split == "none" else args.val_split
    def log(line: str) -> None:  # progress: stderr, unbuffered; stdout has only the summary
        print(line, file=sys.stderr, flush=True)

    data = [folder for folder in args.data.split(",") if folder]
    model, steps = spec.train(data, args.out, config, train_config(args), options, log)
    params = sum(p.numel() for p in model.parameters())
    if os.environ.get("RANK", "0") == "0":  # torchrun: one line per run, not per process
        if args.json:
            print(json.dumps({"model": f"{args.out}/model", "method": args.method, "hand": config.hand,
                              "parameters": params, "steps": steps}))
        else:
            print(f"wrote {args.out}/model ({params:,} parameters)")
    return 0


def add_parser(sub) -> None:
    from equigrasp.methods.registry import get_method, method_names

    trainable = method_names(trainable=True)
    p = sub.add_parser("train", help="train a method on a dataset folder (resumable, torchrun-launchable)",
                       description=f"methods: {', '.join(trainable)}")
    methods = p.add_subparsers(dest="method", required=True, metavar="METHOD")
    for name in trainable:
        spec = get_method(name)
        m = methods.add_parser(name, help=spec.summary)
        m.add_argument("--data", required=True, help="dataset folder (made by `equigrasp synth`); the evaluator "
                                                     "takes several, comma-separated")
        m.add_argument("--out", required=True, help="run folder (resumes if it holds checkpoints)")
        m.add_argument("--hand", default=None, help="hand (default: the config's, shadow)")
        m.add_argument("--val-split", default="val",
                       help="split whose loss is checked at every checkpoint; each stage keeps its best weights "
                            "('none': keep the last step) (val)")
        add_training_arguments(m, steps=False)
        m.add_argument("--json", action="store_true", help="one JSON summary on stdout (progress is on stderr)")
        before = len(m._actions)
        if spec.add_arguments is not None:
            spec.add_arguments(m)
        m.set_defaults(run=run, method_options=tuple(action.dest for action in m._actions[before:]))

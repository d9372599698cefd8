"""``equigrasp pretrain``: pre-train GeoDexGrasp's SIM(3) encoder (disentangled Chamfer) on object clouds.

A ``--config FILE.json`` holds fields of :class:`~equigrasp.models.pretrain.PretrainConfig`; the
optimiser settings are flags. Resumes from its ``--out`` folder when rerun, and runs under
``torchrun`` as DDP (gloo) unchanged.
"""

from __future__ import annotations

import argparse
import os

from equigrasp.cli._training import add_training_arguments, read_json, set_threads, train_config
from equigrasp.errors import InvalidInputError


def run(args: argparse.Namespace) -> int:
    from equigrasp.data.dataset import load_splits
    from equigrasp.data.synthesis.selection import select_objects
    from equigrasp.methods.geodexgrasp.train import pretrain
    from equigrasp.models.pretrain import PretrainConfig

    set_threads(args)
    ids = select_objects(args.objects)
    held_out: set[str] = set()
    for folder in args.exclude_test_of:
        held_out |= set(load_splits(folder).get("test", []))
    kept = [i for i in ids if i not in held_out]
    if not kept:
        raise InvalidInputError("every selected object is a test object of an excluded dataset")
    print(f"pretrain: {len(kept)} objects ({len(ids) - len(kept)} test objects left out) -> {args.out}")
    config = PretrainConfig(**read_json(args.config))
    pretrain(kept, args.out, config, train_config(args), num_points=args.points)
    if os.environ.get("RANK", "0") == "0":  # torchrun: one line per run, not per process
        print(f"wrote {args.out}/encoder.json and encoder.safetensors")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("pretrain", help="pre-train the SIM(3) encoder (disentangled Chamfer) on object clouds")
    p.add_argument("--objects", required=True, help="object ids, set names or SET:N (as for synth)")
    p.add_argument("--exclude-test-of", action="append", default=[], metavar="DATASET",
                   help="leave out the test objects of this dataset folder (repeatable)")
    p.add_argument("--points", type=int, default=2048, help="points per object cloud (2048)")
    p.add_argument("--out", required=True, help="encoder folder (resumes if it holds a checkpoint)")
    add_training_arguments(p, steps=True)
    p.set_defaults(run=run)

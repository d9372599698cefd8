"""``equigrasp demo``: the main job, grasps for the default object from the shipped model, judged
(:func:`equigrasp.demo.run_demo`)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from equigrasp.demo import run_demo

    for line in run_demo(hand_name=args.hand, object_id=args.object, out_dir=args.out, model=args.model,
                         num=args.num, seed=args.seed, preset=args.preset):
        print(line)
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="the main job: grasps for the default object from the shipped model, judged")
    p.add_argument("--hand", default="shadow", help="hand name (see `equigrasp hands`; default shadow)")
    p.add_argument("--object", default=None, help="object id or mesh file, units guessed (default: a 60 x 120 mm cylinder)")
    p.add_argument("--model", default=None, help="model name or folder (default: the shipped geodexgrasp model of the hand)")
    p.add_argument("--num", type=int, default=64, help="grasps (64)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cloud and the sampler (0)")
    p.add_argument("--preset", default="default", help="shake-test preset: default, dexgraspbench")
    p.add_argument("--out", default="equigrasp-demo", help="output folder (default: ./equigrasp-demo)")
    p.set_defaults(run=run)

"""The ``equigrasp`` command line.

Every command prints what it did; errors that come from bad input print one line saying what to
fix (no traceback) and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from equigrasp.errors import EquigraspError, MissingExtraError


def _hands(args: argparse.Namespace) -> int:
    from equigrasp.hands import get_hand, hand_names

    rows = []
    for name in hand_names():
        try:
            hand = get_hand(name)
        except MissingExtraError as exc:
            rows.append({"name": name, "installed": False, "error": str(exc)})
            continue
        limits = hand.joint_limits.tolist()
        rows.append({
            "name": name, "installed": True, "dof": hand.dof, "root_body": hand.root_body,
            "joint_names": list(hand.joint_names),
            "joint_limits": [[round(lo, 6), round(hi, 6)] for lo, hi in limits],
        })
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for row in rows:
        if not row["installed"]:
            print(f"{row['name']:8s} not installed: {row['error']}")
            continue
        print(f"{row['name']:8s} {row['dof']:2d} joints, root body {row['root_body']!r}")
        print("         " + ", ".join(row["joint_names"]))
    return 0


def _objects(args: argparse.Namespace) -> int:
    from equigrasp.objects import object_sizes

    rows = [{"id": object_id, "extents_m": [round(float(e), 5) for e in extents]}
            for object_id, extents in object_sizes(args.set)]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{len(rows)} objects in set {args.set!r} (extents in mm)")
    for row in rows:
        dims = " x ".join(f"{1000 * e:5.1f}" for e in row["extents_m"])
        print(f"  {row['id']:40s} {dims}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from equigrasp.demo import run_demo

    for line in run_demo(hand_name=args.hand, object_id=args.object, out_dir=args.out, model=args.model,
                         num=args.num, seed=args.seed, preset=args.preset):
        print(line)
    return 0


def _serve(args: argparse.Namespace) -> int:
    from equigrasp.errors import InvalidInputError
    from equigrasp.service import ServiceLimits, serve

    models = {}
    for entry in args.model:
        name, sep, folder = entry.partition("=")
        if not sep or not name or not folder:
            raise InvalidInputError(f"--model takes NAME=DIR, got {entry!r}")
        models[name] = folder
    limits = ServiceLimits(workers=args.workers, queue=args.queue, timeout_s=args.timeout, max_num=args.max_num)
    serve(args.host, args.port, limits=limits, models=models)
    return 0


def _eval(args: argparse.Namespace) -> int:
    from equigrasp.eval.cli import run_eval_command

    return run_eval_command(args.grasps, args.object, preset=args.preset, json_out=args.json,
                            out_dir=args.out)


def _export(args: argparse.Namespace) -> int:
    from equigrasp.api import export_file

    written = export_file(args.grasps, args.out, object_ref=args.object, preset=args.preset)
    print(f"wrote {len(written.grasp_files)} DexGraspBench grasp files under {args.out} "
          f"(object folder {written.object_dir})")
    return 0


def _import(args: argparse.Namespace) -> int:
    from equigrasp.data.importers import run_import_command

    return run_import_command(args.format, args.path, args.out)


def _synth(args: argparse.Namespace) -> int:
    import dataclasses
    import shlex

    from equigrasp.data.synthesis.config import synthesis_preset
    from equigrasp.data.synthesis.runner import run_synthesis
    from equigrasp.errors import InvalidInputError

    config = synthesis_preset(args.preset)
    changes = {k: v for k, v in (("batch_size", args.batch_size), ("iterations", args.iterations)) if v is not None}
    config = dataclasses.replace(config, **changes)
    if args.target_passed is not None and args.max_rounds == 1:
        raise InvalidInputError("--target-passed needs --max-rounds > 1 (one round is one batch: nothing to stop early)")
    command = shlex.join(["equigrasp", *args.argv])
    index = run_synthesis(args.hand, args.objects, args.out, config=config, seed=args.seed, judge=args.judge,
                          target_passed=args.target_passed, max_rounds=args.max_rounds, keep_failed=args.keep_failed,
                          scales=_scales(args.scales), also_judge=_names(args.also_judge),
                          splits_from=args.splits_from, workers=args.workers, ray_address=args.ray_address,
                          info={"command": command, "preset": args.preset})
    objects = index["objects"].values()
    kept, passed = sum(o["grasps"] for o in objects), sum(o["passed"] for o in objects)
    candidates = sum(o["candidates"] for o in objects)
    if args.json:
        print(json.dumps({"out": args.out, "hand": args.hand, "objects": len(index["objects"]),
                          "candidates": candidates, "grasps": kept, "passed": passed}))
    else:
        print(f"{len(index['objects'])} objects, {passed}/{candidates} candidates passed the judge"
              + (f", {kept} grasps kept" if kept != candidates else "") + f" -> {args.out}")
    return 0


def _scales(text: str | None) -> list[float]:
    from equigrasp.errors import InvalidInputError

    try:
        return [float(item) for item in _names(text)]
    except ValueError:
        raise InvalidInputError(f"--scales takes comma-separated numbers like 0.80,1.25, got {text!r}") from None


def _names(text: str | None) -> list[str]:
    return [item.strip() for item in (text or "").split(",") if item.strip()]


def _card(args: argparse.Namespace) -> int:
    from pathlib import Path

    from equigrasp._io import atomic_write
    from equigrasp.data.card import dataset_card

    notes = Path(args.notes).read_text().strip() if args.notes else ""
    text = dataset_card(args.dataset, args.name or Path(args.dataset).name, wall_seconds=args.wall_seconds,
                        notes=notes)
    if args.out is None:
        print(text, end="")
        return 0
    with atomic_write(args.out, "w") as f:
        f.write(text)
    print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from equigrasp import __version__

    parser = argparse.ArgumentParser(
        prog="equigrasp", description="Learned grasp generation for robot hands, on a CPU.")
    parser.add_argument("--version", action="version", version=f"equigrasp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("hands", help="list the hands with their joints")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(run=_hands)

    p = sub.add_parser("objects", help="list the objects of a built-in set with their sizes")
    p.add_argument("--set", default="primitives",
                   help="object set: primitives (default), household, shapes")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(run=_objects)

    p = sub.add_parser("eval", help="judge a grasp file in the MuJoCo shake test and report metrics")
    p.add_argument("--grasps", required=True, help="grasp file (HDF5, docs/grasp-format.md)")
    p.add_argument("--object", default=None,
                   help="object id or mesh file (default: the file's object_id)")
    p.add_argument("--preset", default="default", help="shake-test preset: default, dexgraspbench")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON")
    p.add_argument("--out", default=None, help="report folder (default: ./eval_<file stem>)")
    p.set_defaults(run=_eval)

    p = sub.add_parser("export", help="write grasps in another project's format")
    p.add_argument("--format", required=True, choices=["dexgraspbench"], help="target format")
    p.add_argument("--grasps", required=True, help="grasp file (HDF5, docs/grasp-format.md)")
    p.add_argument("--object", default=None,
                   help="object id or mesh file (default: the file's object_id)")
    p.add_argument("--preset", default="dexgraspbench",
                   help="preset whose pregrasp/squeeze rule fills grasps without their own")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(run=_export)

    p = sub.add_parser("import", help="convert a public grasp dataset into equigrasp grasp files")
    p.add_argument("format", help="dexgraspnet, multidex, dexgraspanything or acronym")
    p.add_argument("path", help="a source file or a folder of them")
    p.add_argument("--out", required=True, help="output folder (one grasp file per object)")
    p.set_defaults(run=_import)

    p = sub.add_parser("synth", help="synthesise and judge grasps, one dataset shard per object")
    p.add_argument("--hand", required=True, help="hand name (see `equigrasp hands`)")
    p.add_argument("--objects", required=True,
                   help="comma-separated object ids, set names (all of a set) or SET:N (N of a set)")
    p.add_argument("--out", required=True, help="dataset folder; a rerun skips the objects already done")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: all CPUs)")
    p.add_argument("--ray-address", default=None,
                   help="run as Ray tasks: 'local' or a cluster address (equigrasp[distributed])")
    p.add_argument("--preset", default="fast", help="synthesis config: fast (default; the v1 datasets'), quick (about twice the validated "
                   "grasps per second), dexgraspnet (DexGraspNet's own schedule)")
    p.add_argument("--batch-size", type=int, default=None, help="candidates per object (preset's)")
    p.add_argument("--iterations", type=int, default=None, help="annealing steps (preset's)")
    p.add_argument("--target-passed", type=int, default=None,
                   help="per object, synthesise rounds of --batch-size until this many passed the judge")
    p.add_argument("--max-rounds", type=int, default=1, help="at most this many rounds per object (1)")
    p.add_argument("--keep-failed", type=int, default=None, metavar="K",
                   help="keep every passing candidate but only the first K failing ones per object (default: all)")
    p.add_argument("--seed", type=int, default=0, help="base seed (each object's is derived from it)")
    p.add_argument("--judge", default="default", help="shake-test preset: default, dexgraspbench")
    p.add_argument("--also-judge", default=None, metavar="PRESETS",
                   help="comma-separated further shake-test presets; each candidate's verdict is metric judge_<preset>")
    p.add_argument("--scales", default=None, metavar="S1,S2",
                   help="also build every object at these scales (ids <set>/<key>@0.80); objects outside the hand's "
                   "graspable range are left out")
    p.add_argument("--splits-from", default=None, metavar="DIR",
                   help="an earlier dataset whose objects keep their split (test stays test); splits over base "
                   "objects with nested training subsets (subsets.json)")
    p.add_argument("--json", action="store_true", help="one JSON summary on stdout (progress stays on stderr)")
    p.set_defaults(run=_synth)

    p = sub.add_parser("card", help="write a dataset folder's card (Markdown) from its shards")
    p.add_argument("dataset", help="dataset folder (made by `equigrasp synth`)")
    p.add_argument("--name", default=None, help="title (default: the folder name)")
    p.add_argument("--out", default=None, help="Markdown file (default: print)")
    p.add_argument("--wall-seconds", type=float, default=None, help="the build's wall time, to report")
    p.add_argument("--notes", default=None, help="a Markdown file whose text is added to the card")
    p.set_defaults(run=_card)

    from equigrasp.cli_train import add_parsers

    add_parsers(sub)

    from equigrasp.cli_sample import add_parser as add_sample_parser

    add_sample_parser(sub)

    p = sub.add_parser("serve", help="serve grasps over HTTP (JSON API, OpenAPI at /openapi.json)")
    p.add_argument("--host", default="127.0.0.1", help="address (127.0.0.1: this machine only; no authentication)")
    p.add_argument("--port", type=int, default=8000, help="port (8000)")
    p.add_argument("--model", action="append", default=[], metavar="NAME=DIR",
                   help="also serve the model saved in DIR as NAME (repeatable)")
    p.add_argument("--workers", type=int, default=1, help="requests computed at once (1)")
    p.add_argument("--queue", type=int, default=16, help="requests that may wait; more are answered 429 (16)")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds a request may take, waiting included (120)")
    p.add_argument("--max-num", type=int, default=1024, help="grasps per request (1024)")
    p.set_defaults(run=_serve)

    from equigrasp.cli_view import add_parser as add_view_parser

    add_view_parser(sub)

    p = sub.add_parser("demo", help="the main job: grasps for the default object from the shipped model, judged")
    p.add_argument("--hand", default="shadow", help="hand name (see `equigrasp hands`; default shadow)")
    p.add_argument("--object", default=None, help="object id or mesh file, units guessed (default: a 60 x 120 mm cylinder)")
    p.add_argument("--model", default=None, help="model name or folder (default: the shipped geodexgrasp model of the hand)")
    p.add_argument("--num", type=int, default=64, help="grasps (64)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cloud and the sampler (0)")
    p.add_argument("--preset", default="default", help="shake-test preset: default, dexgraspbench")
    p.add_argument("--out", default="equigrasp-demo", help="output folder (default: ./equigrasp-demo)")
    p.set_defaults(run=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        return args.run(args)
    except EquigraspError as exc:
        print(f"equigrasp {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

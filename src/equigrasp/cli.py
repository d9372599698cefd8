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

    for line in run_demo(hand_name=args.hand, object_id=args.object, out_dir=args.out):
        print(line)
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

    p = sub.add_parser("demo", help="load the default hand and object and draw them")
    p.add_argument("--hand", default="shadow", help="hand name (see `equigrasp hands`)")
    p.add_argument("--object", default=None, help="object id or mesh file (default: a primitive)")
    p.add_argument("--out", default="demo", help="output folder (default: ./demo)")
    p.set_defaults(run=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except EquigraspError as exc:
        print(f"equigrasp {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

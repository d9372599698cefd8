"""``equigrasp objects``: the objects of a built-in set with their sizes."""

from __future__ import annotations

import argparse
import json


def run(args: argparse.Namespace) -> int:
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


def add_parser(sub) -> None:
    p = sub.add_parser("objects", help="list the objects of a built-in set with their sizes")
    p.add_argument("--set", default="primitives",
                   help="object set: primitives (default), household, shapes")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(run=run)

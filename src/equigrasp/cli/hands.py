"""``equigrasp hands``: the registered hands with their joints."""

from __future__ import annotations

import argparse
import json

from equigrasp.errors import MissingExtraError


def run(args: argparse.Namespace) -> int:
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


def add_parser(sub) -> None:
    p = sub.add_parser("hands", help="list the hands with their joints")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(run=run)

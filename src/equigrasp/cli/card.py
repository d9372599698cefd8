"""``equigrasp card DATASET``: a dataset folder's card (Markdown) from its shards."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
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


def add_parser(sub) -> None:
    p = sub.add_parser("card", help="write a dataset folder's card (Markdown) from its shards")
    p.add_argument("dataset", help="dataset folder (made by `equigrasp synth`)")
    p.add_argument("--name", default=None, help="title (default: the folder name)")
    p.add_argument("--out", default=None, help="Markdown file (default: print)")
    p.add_argument("--wall-seconds", type=float, default=None, help="the build's wall time, to report")
    p.add_argument("--notes", default=None, help="a Markdown file whose text is added to the card")
    p.set_defaults(run=run)

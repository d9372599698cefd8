"""``equigrasp import FORMAT PATH``: a public grasp dataset as equigrasp grasp files (:mod:`equigrasp.data.importers`)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from equigrasp.data.importers import run_import_command

    return run_import_command(args.format, args.path, args.out)


def add_parser(sub) -> None:
    p = sub.add_parser("import", help="convert a public grasp dataset into equigrasp grasp files")
    p.add_argument("format", help="dexgraspnet, multidex, dexgraspanything or acronym")
    p.add_argument("path", help="a source file or a folder of them")
    p.add_argument("--out", required=True, help="output folder (one grasp file per object)")
    p.set_defaults(run=run)

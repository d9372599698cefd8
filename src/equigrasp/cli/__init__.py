"""The ``equigrasp`` command line: one module per command, each a thin adapter over
:mod:`equigrasp.api` (or the layer that owns the work) with ``add_parser(sub)`` and ``run(args)``.

Every command prints what it did; errors that come from bad input print one line saying what to
fix (no traceback) and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from equigrasp.errors import EquigraspError

# in the order `equigrasp --help` lists them
COMMANDS = ("hands", "objects", "eval", "export", "import_", "synth", "relabel", "card", "pretrain", "train", "sample",
            "serve", "view", "demo")


def build_parser() -> argparse.ArgumentParser:
    from equigrasp import __version__

    parser = argparse.ArgumentParser(
        prog="equigrasp", description="Learned grasp generation for robot hands, on a CPU.")
    parser.add_argument("--version", action="version", version=f"equigrasp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f"{__name__}.{name}").add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse printed the help, the version or a usage error
        return 0 if exc.code is None else int(exc.code)
    args.argv = argv
    try:
        return args.run(args)
    except EquigraspError as exc:
        print(f"equigrasp {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

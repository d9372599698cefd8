"""``equigrasp export``: a grasp file in another project's format (:func:`equigrasp.api.export_file`)."""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from equigrasp.api import export_file

    written = export_file(args.grasps, args.out, object_ref=args.object, preset=args.preset, units=args.units)
    print(f"wrote {len(written.grasp_files)} DexGraspBench grasp files under {args.out} "
          f"(object folder {written.object_dir})")
    return 0


def add_parser(sub) -> None:
    from equigrasp.objects.inputs import UNITS_HELP, UNITS_NAMES

    p = sub.add_parser("export", help="write grasps in another project's format")
    p.add_argument("--format", required=True, choices=["dexgraspbench"], help="target format")
    p.add_argument("--grasps", required=True, help="grasp file (HDF5, docs/grasp-format.md)")
    p.add_argument("--object", default=None,
                   help="object id or mesh file (default: the file's object_id)")
    p.add_argument("--units", default="auto", choices=UNITS_NAMES, help=UNITS_HELP)
    p.add_argument("--preset", default="dexgraspbench",
                   help="preset whose pregrasp/squeeze rule fills grasps without their own")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(run=run)

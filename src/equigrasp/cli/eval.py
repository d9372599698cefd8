"""``equigrasp eval --grasps FILE --object ID|PATH [--units auto] [--judge shake] [--preset default] [--json] [--out DIR]``.

:func:`run_eval_command` judges a grasp file on one object with a judge of the registry
(:mod:`equigrasp.eval.judges`; :func:`equigrasp.api.evaluate_file`), computes every metric,
writes the report files and prints a summary (or, with ``--json``, the whole report as JSON on
stdout). Progress goes to stderr.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from equigrasp.eval.report import Report, format_value


def summary_lines(report: Report, written: dict[str, Path]) -> Iterator[str]:
    """The lines printed after an evaluation (``-`` for figures not measured)."""
    s = report.summary
    f = format_value
    yield (f"{report.method}: {s['n_grasps']} grasps of hand {report.hand} on "
           f"{s['n_objects']} object(s), judge {report.settings.get('judge')}")
    if "success_rate" in s:
        directions = ", ".join(f"{k} {f(v, 0, 100.0)}" for k, v in (s.get("direction_rates") or {}).items())
        yield f"success {f(s['success_rate'], 1, 100.0)} % (per direction, %: {directions})"
    yield (f"penetration mean {f(s['penetration_mean_mm'])} mm, max {f(s['penetration_max_mm'])} mm; "
           f"{f(s['contacts_per_grasp'], 1)} contacts, {f(s['fingers_in_contact'])} fingers per grasp")
    yield (f"diversity of successful grasps: joint std {f(s['joint_std_rad'], 3)} rad, rotation "
           f"{f(s['rotation_diversity_deg'], 1)} deg; Q1 mean {f(s.get('q1_mean'), 4)}")
    if "judge_time_per_grasp_s" in s:
        yield f"judge time {f(s['judge_time_per_grasp_s'], 3)} s per grasp"
    yield "wrote " + ", ".join(str(p) for p in written.values())


def run_eval_command(grasps_path: str | os.PathLike, object_ref: str | None = None,
                     preset: str = "default", json_out: bool = False,
                     out_dir: str | os.PathLike | None = None, *, judge: str = "shake", units: str = "auto",
                     stdout: TextIO | None = None) -> int:
    """Judge a grasp file on one object and write the report; returns the exit status (0).

    Args:
        grasps_path: an equigrasp grasp file (HDF5, docs/grasp-format.md).
        object_ref: object id of a built-in set or a mesh path; None uses the file's object_id.
        preset: the judge's preset (``default``, ``dexgraspbench``).
        json_out: print the whole report as JSON instead of the summary lines.
        out_dir: where report.json / report.md / the plots go (default ``eval_<file stem>``).
        judge: the judge's name (``shake``, ``lift``).
        units: the unit of a mesh file (``auto``, ``m``, ``cm``, ``mm``), as ``equigrasp sample`` reads it.

    Bad input raises :class:`~equigrasp.errors.EquigraspError` subclasses (the CLI prints them).
    """
    from equigrasp.api import evaluate_file

    stdout = sys.stdout if stdout is None else stdout
    report, written = evaluate_file(grasps_path, object_ref, preset=preset, by=judge, out_dir=out_dir, units=units)
    if json_out:
        json.dump(report.to_dict(), stdout, indent=2, allow_nan=False)
        stdout.write("\n")
    else:
        for line in summary_lines(report, written):
            stdout.write(line + "\n")
    return 0


def run(args) -> int:
    return run_eval_command(args.grasps, args.object, preset=args.preset, json_out=args.json, out_dir=args.out,
                            judge=args.judge, units=args.units)


def add_parser(sub) -> None:
    from equigrasp.eval.judges import DEFAULT_JUDGE, judge_names
    from equigrasp.objects.inputs import UNITS_HELP, UNITS_NAMES

    p = sub.add_parser("eval", help="judge a grasp file in the MuJoCo shake test and report metrics")
    p.add_argument("--grasps", required=True, help="grasp file (HDF5, docs/grasp-format.md)")
    p.add_argument("--object", default=None,
                   help="object id or mesh file (default: the file's object_id)")
    p.add_argument("--units", default="auto", choices=UNITS_NAMES, help=UNITS_HELP)
    p.add_argument("--judge", default=DEFAULT_JUDGE, choices=judge_names(),
                   help=f"judge: shake (the shake test), lift (the lift test of parallel-jaw grasps) ({DEFAULT_JUDGE})")
    p.add_argument("--preset", default="default", help="the judge's preset: default, dexgraspbench")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON")
    p.add_argument("--out", default=None, help="report folder (default: ./eval_<file stem>)")
    p.set_defaults(run=run)

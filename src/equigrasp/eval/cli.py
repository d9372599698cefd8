"""``equigrasp eval --grasps FILE --object ID|PATH [--preset default] [--json] [--out DIR]``.

:func:`run_eval_command` is what the CLI calls: it judges a grasp file on one object with the
shake test, computes every metric, writes the report files and prints a summary (or, with
``--json``, the whole report as JSON on stdout). Progress goes to stderr.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from equigrasp.errors import InvalidInputError
from equigrasp.eval.evaluate import EvalConfig, evaluate
from equigrasp.eval.report import Report, format_value
from equigrasp.grasp import Grasp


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


def default_out_dir(grasps_path: str | os.PathLike) -> Path:
    """``eval_<grasp file stem>`` in the working directory."""
    return Path(f"eval_{Path(grasps_path).stem}")


def judge_grasps(grasps: Grasp, obj, *, preset: str = "default", method: str | None = None,
                 settings: dict | None = None) -> Report:
    """Every metric of one object's grasps, judged by the shake test ``preset`` (its friction,
    density and mass used by the force metrics too); ``obj`` is an id, a mesh path or an ObjectModel."""
    from equigrasp.eval.shake import shake_judge

    judge = shake_judge(preset, progress=len(grasps) > 1)
    shake = judge.config
    config = EvalConfig(friction=shake.friction[0], object_density=shake.object_density,
                        object_mass=shake.object_mass, progress=False)
    return evaluate(grasps, [obj], judge=judge, n=None, config=config, method=method,
                    settings={"preset": shake.name, **(settings or {})})


def run_eval_command(grasps_path: str | os.PathLike, object_ref: str | None = None,
                     preset: str = "default", json_out: bool = False,
                     out_dir: str | os.PathLike | None = None, *,
                     stdout: TextIO | None = None) -> int:
    """Judge a grasp file on one object and write the report; returns the exit status (0).

    Args:
        grasps_path: an equigrasp grasp file (HDF5, docs/grasp-format.md).
        object_ref: object id of a built-in set or a mesh path; None uses the file's object_id.
        preset: shake-test preset (``default``, ``dexgraspbench``).
        json_out: print the whole report as JSON instead of the summary lines.
        out_dir: where report.json / report.md / the plots go (default ``eval_<file stem>``).

    Bad input raises :class:`~equigrasp.errors.EquigraspError` subclasses (the CLI prints them).
    """
    stdout = sys.stdout if stdout is None else stdout
    grasps = Grasp.load(grasps_path)
    object_ref = object_ref if object_ref is not None else grasps.object_id
    if object_ref is None:
        raise InvalidInputError(f"{grasps_path} names no object (no object_id attribute); "
                                "pass --object ID|PATH")
    report = judge_grasps(grasps, object_ref, preset=preset, method=Path(grasps_path).name,
                          settings={"grasps_file": str(grasps_path)})
    written = report.write(out_dir if out_dir is not None else default_out_dir(grasps_path))
    if json_out:
        json.dump(report.to_dict(), stdout, indent=2, allow_nan=False)
        stdout.write("\n")
    else:
        for line in summary_lines(report, written):
            stdout.write(line + "\n")
    return 0

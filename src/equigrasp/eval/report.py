"""An evaluation's results and how they are written: JSON, a Markdown report, PNG plots.

``report.json`` holds everything (settings, summary, per-object metrics and per-grasp values;
NaN is written as ``null`` so any JSON reader can parse it); ``report.md`` is the same for
people, with a per-object table; ``success_by_object.png`` (only when a judge ran) and
``penetration_hist.png``. Every file is written atomically.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from equigrasp._io import atomic_write
from equigrasp.errors import InvalidInputError
from equigrasp.eval.plots import plot_penetration_histogram, plot_success_by_object

REPORT_VERSION = 1


@dataclasses.dataclass
class ObjectResult:
    """Results on one object.

    Attributes:
        object_id: the object's name.
        n_grasps: grasps evaluated.
        metrics: named figures (``success_rate``, ``direction_rates``, ``penetration_mean_mm``,
            ``penetration_max_mm``, ``contacts``, ``diversity``, ``coverage``, ``emd``,
            ``friction_violation_rate``, ``wrench_residual``, ``q1_mean``,
            ``sample_time_per_grasp_s``, ``judge_time_per_grasp_s``; absent when not measured).
        per_grasp: name -> list of B values (``success``, ``penetration_mm``, ...).
    """

    object_id: str
    n_grasps: int
    metrics: dict[str, Any]
    per_grasp: dict[str, list]


@dataclasses.dataclass
class Report:
    """An evaluation of one method on a list of objects."""

    method: str
    hand: str | None
    settings: dict[str, Any]
    summary: dict[str, Any]
    objects: list[ObjectResult]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (NaN and infinities become None)."""
        raw = {"report_version": REPORT_VERSION, "method": self.method, "hand": self.hand,
               "settings": self.settings, "summary": self.summary,
               "objects": [dataclasses.asdict(o) for o in self.objects]}
        return json_ready(raw)

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> Report:
        """Inverse of :meth:`to_dict` (None stays None)."""
        if data.get("report_version") != REPORT_VERSION:
            raise InvalidInputError(f"report_version {data.get('report_version')!r} is not "
                                    f"{REPORT_VERSION}; re-run the evaluation with this equigrasp")
        objects = [ObjectResult(**o) for o in data["objects"]]
        return Report(data["method"], data["hand"], data["settings"], data["summary"], objects)

    @staticmethod
    def load(path: str | os.PathLike) -> Report:
        """Read a ``report.json``."""
        return Report.from_dict(json.loads(Path(path).read_text()))

    def to_markdown(self) -> str:
        return render_markdown(self)

    def write(self, out_dir: str | os.PathLike) -> dict[str, Path]:
        """Write the report files into ``out_dir``; returns name -> path of what was written."""
        out = Path(out_dir)
        written = {"json": out / "report.json", "markdown": out / "report.md"}
        with atomic_write(written["json"], "w") as f:
            json.dump(self.to_dict(), f, indent=2, allow_nan=False)
        if any("success_rate" in o.metrics for o in self.objects):
            written["success_plot"] = plot_success_by_object(
                out / "success_by_object.png", [o.object_id for o in self.objects],
                [o.metrics.get("success_rate", math.nan) for o in self.objects],
                title=f"{self.method}: success rate by object")
        depths = [d for o in self.objects for d in o.per_grasp.get("penetration_mm", [])]
        written["penetration_plot"] = plot_penetration_histogram(
            out / "penetration_hist.png", depths, title=f"{self.method}: penetration depth per grasp")
        with atomic_write(written["markdown"], "w") as f:
            f.write(render_markdown(self, plots=[p.name for k, p in written.items()
                                                 if k.endswith("_plot")]))
        return written


def json_ready(value: Any) -> Any:
    """``value`` with NaN and infinities as None and numpy / torch scalars as Python ones, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:  # numpy / torch scalars
        return json_ready(value.item())
    return value


def format_value(value: Any, digits: int = 2, scale: float = 1.0) -> str:
    """``scale * value`` with ``digits`` decimals; ``-`` for None, NaN and infinities."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{scale * float(value):.{digits}f}"


# (header, getter, digits, scale) of the per-object table
_COLUMNS = (
    ("success %", lambda m: m.get("success_rate"), 1, 100.0),
    ("pen. mean mm", lambda m: m.get("penetration_mean_mm"), 2, 1.0),
    ("pen. max mm", lambda m: m.get("penetration_max_mm"), 2, 1.0),
    ("contacts", lambda m: m.get("contacts", {}).get("contacts_per_grasp"), 1, 1.0),
    ("fingers", lambda m: m.get("contacts", {}).get("fingers_in_contact"), 2, 1.0),
    ("joint std rad", lambda m: m.get("diversity", {}).get("joint_std_rad"), 3, 1.0),
    ("rot. div. deg", lambda m: m.get("diversity", {}).get("rotation_diversity_deg"), 1, 1.0),
    ("coverage %", lambda m: m.get("coverage"), 1, 100.0),
    ("EMD", lambda m: (m.get("emd") or {}).get("emd"), 3, 1.0),
    ("Q1", lambda m: m.get("q1_mean"), 3, 1.0),
    ("s/grasp", lambda m: m.get("sample_time_per_grasp_s"), 4, 1.0),
)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def render_markdown(report: Report, plots: list[str] = ()) -> str:
    """The Markdown report: settings, summary, per-direction rates, per-object table, plots."""
    s = report.summary
    lines = [f"# Evaluation of {report.method}", ""]
    lines += [f"- hand: {report.hand}", f"- objects: {s.get('n_objects')}, grasps: {s.get('n_grasps')}"]
    lines += [f"- {k}: {v}" for k, v in report.settings.items() if not isinstance(v, Mapping)]
    lines += ["", "## Summary", ""]
    summary_rows = [
        ["success rate (all grasps)", format_value(s.get("success_rate"), 1, 100.0) + " %"],
        ["success rate (mean over objects)", format_value(s.get("success_rate_object_mean"), 1, 100.0) + " %"],
        ["penetration mean / max",
         f"{format_value(s.get('penetration_mean_mm'))} / {format_value(s.get('penetration_max_mm'))} mm"],
        ["contacts per grasp / fingers in contact",
         f"{format_value(s.get('contacts_per_grasp'), 1)} / {format_value(s.get('fingers_in_contact'))}"],
        ["joint std (successful grasps)", format_value(s.get("joint_std_rad"), 3) + " rad"],
        ["rotation diversity (successful grasps)", format_value(s.get("rotation_diversity_deg"), 1) + " deg"],
        ["PCA cumulative explained variance, 1..5",
         ", ".join(format_value(v, 3) for v in s.get("pca_cumulative") or []) or "-"],
        ["coverage / EMD", f"{format_value(s.get('coverage'), 1, 100.0)} % / {format_value(s.get('emd'), 3)}"],
        ["friction-violation rate", format_value(s.get("friction_violation_rate"), 3)],
        ["wrench residual", format_value(s.get("wrench_residual"), 4)],
        ["Q1 mean", format_value(s.get("q1_mean"), 4)],
        ["time per grasp: sampling / judging",
         f"{format_value(s.get('sample_time_per_grasp_s'), 4)} / {format_value(s.get('judge_time_per_grasp_s'), 4)} s"],
    ]
    lines += _table(["figure", "value"], summary_rows)
    directions = s.get("direction_rates") or {}
    if directions:
        lines += ["", "## Success per push direction", ""]
        lines += _table(list(directions), [[format_value(v, 1, 100.0) for v in directions.values()]])
    lines += ["", "## Per object", ""]
    header = ["object", "grasps"] + [c[0] for c in _COLUMNS]
    rows = [[o.object_id, str(o.n_grasps)] + [format_value(get(o.metrics), d, k) for _, get, d, k in _COLUMNS]
            for o in report.objects]
    lines += _table(header, rows)
    if plots:
        lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in plots]
    return "\n".join(lines) + "\n"

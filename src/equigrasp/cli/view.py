"""``equigrasp view FILE``: the grasps of a grasp file in 3-D.

    equigrasp view grasps.h5                      # writes grasps.html beside it (offline page)
    equigrasp view grasps.h5 --object mug.obj --out page.html
    equigrasp view grasps.h5 --live --port 8080   # viser on 127.0.0.1 (pip install 'equigrasp[live]')

The object is the file's ``object_id`` unless ``--object`` names one. Per-grasp judge results are
shown when there are any: ``--report report.json`` (from ``equigrasp eval`` or ``sample --judge``),
else the ``<stem>_report/report.json`` that ``sample --judge`` writes beside the file, else a
``report.json`` in the same folder that names the file (the demo's), else the labels of a dataset
shard.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import h5py
import numpy as np
import torch

from equigrasp.errors import InvalidInputError

SHOWN_BY_DEFAULT = 64
VIEW_POINTS = 20_000  # dots drawn for a point-cloud object


def file_results(path: Path, report: str | None) -> dict[str, list]:
    """Per-grasp results for a grasp file (see the module docstring); {} when there are none."""
    from equigrasp.viz.viewer import report_results

    if report is not None:
        return report_results(report)
    beside = path.with_name(path.stem + "_report") / "report.json"  # sample --judge
    if beside.exists():
        return report_results(beside)
    folder = path.parent / "report.json"  # the demo's, if it is this file's
    if folder.exists():
        try:
            judged = json.loads(folder.read_text()).get("settings", {}).get("grasps_file")
        except (OSError, ValueError, AttributeError):
            judged = None
        if judged is not None and Path(judged).name == path.name:
            return report_results(folder)
    results: dict[str, list] = {}
    with h5py.File(path, "r") as f:
        if "labels/success" in f:
            results["success"] = np.asarray(f["labels/success"], bool).tolist()
        if "metrics/penetration" in f:
            results["penetration_mm"] = (1000 * np.asarray(f["metrics/penetration"], float)).tolist()
    return results


def run(args: argparse.Namespace) -> int:
    from equigrasp.grasp import Grasp
    from equigrasp.objects.inputs import load_input
    from equigrasp.viz.viewer import write_viewer

    if args.num < 1:
        raise InvalidInputError(f"--num must be at least 1, got {args.num}")
    path = Path(args.grasps)
    grasps = Grasp.load(path)
    object_ref = args.object if args.object is not None else grasps.object_id
    if object_ref is None:
        raise InvalidInputError(f"{path} names no object (no object_id attribute); pass --object ID|PATH")
    if args.object is None and object_ref.startswith("file/"):
        raise InvalidInputError(f"{path}'s grasps are for the file {object_ref[5:]!r}; pass it with --object PATH "
                                "(and --units, --intrinsics as when sampling)")
    given = load_input(object_ref, points=VIEW_POINTS, generator=torch.Generator().manual_seed(0), units=args.units,
                       intrinsics=args.intrinsics, mask=args.mask)
    shape = given.object.mesh if given.object is not None else given.cloud[:, :3].numpy()
    results = file_results(path, args.report)
    if results and len(next(iter(results.values()))) != len(grasps):
        raise InvalidInputError(f"the judge results have {len(next(iter(results.values())))} entries for "
                                f"{len(grasps)} grasps in {path}; pass the report of this file with --report")
    count = min(len(grasps), args.num)
    grasps, results = grasps[:count], {k: v[:count] for k, v in results.items()}
    if args.live:
        from equigrasp.viz.live import LiveViewer

        if given.object is None:
            raise InvalidInputError("--live shows meshes; view a cloud's grasps in the offline page (drop --live)")
        viewer = LiveViewer(grasps, shape, results=results, host=args.host, port=args.port)
        print(f"showing {count} grasps on http://{args.host}:{viewer.port} (Ctrl-C stops)")
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            viewer.stop()
        return 0
    out = Path(args.out) if args.out else path.with_suffix(".html")
    write_viewer(out, grasps, shape, results=results, title=f"{count} {grasps.hand} grasps on {given.name}")
    print(f"wrote {out} ({count} of the file's grasps; open it in a browser, it needs no network)")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="show a grasp file's grasps in 3-D (offline HTML page, or --live)")
    p.add_argument("grasps", help="grasp file (.h5), e.g. from `equigrasp sample` or a dataset shard")
    p.add_argument("--object", default=None,
                   help="object id, mesh, point cloud or depth image (default: the file's object_id)")
    p.add_argument("--units", default="auto", help="units of an object file, as for sample (auto)")
    p.add_argument("--intrinsics", default=None, help="camera intrinsics JSON, for a depth image")
    p.add_argument("--mask", default=None, help="object mask, for a depth image")
    p.add_argument("--report", default=None, help="report.json with per-grasp judge results")
    p.add_argument("--num", type=int, default=SHOWN_BY_DEFAULT, help=f"grasps shown, from the first ({SHOWN_BY_DEFAULT})")
    p.add_argument("--out", default=None, help="page to write (default: the grasp file with .html)")
    p.add_argument("--live", action="store_true", help="serve with viser instead of writing a page")
    p.add_argument("--host", default="127.0.0.1", help="--live address (127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="--live port (8080)")
    p.set_defaults(run=run)

"""Does another MuJoCo change the judge's verdicts? Record them under one version, compare two.

Run, once per MuJoCo version (each in its own venv)::

    python bench/judge_versions.py record --out verdicts-4.0.1.json
    python bench/judge_versions.py record --out verdicts-4.1.0.json
    python bench/judge_versions.py compare verdicts-4.0.1.json verdicts-4.1.0.json

``record`` judges, under both presets (``default``, ``dexgraspbench``), in one process:

* the calibration cases of ``tests/test_sim_calibration.py``: the wrapped power grasp on the 12
  cm cylinder (``sim/calibration.py``, closed in MuJoCo, so the grasp itself may differ between
  versions), the same grasp 10 cm back, pushed 4 mm and 25 mm in;
* ``--per-object`` passing and as many failing grasps of every ``shadow-v1`` test object (the
  first ones in shard order, so the same grasps under every version).

and writes every verdict, reason, penetration and per-direction displacement with the MuJoCo
version. ``compare`` prints, per preset, how many verdicts agree, the grasps whose verdict
changed, and how far the measured figures moved. Exit code 1 if any verdict changed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import mujoco
import numpy as np

from equigrasp._io import atomic_write
from equigrasp.data.dataset import load_splits
from equigrasp.data.shards import read_shard, shard_path
from equigrasp.hands import get_hand
from equigrasp.sim import ShakeTest, build_scene, judge_grasps
from equigrasp.sim.calibration import CYLINDER, wrapped_cylinder_grasp

PRESETS = ("default", "dexgraspbench")
DATA = Path(__file__).resolve().parents[1] / "datasets" / "shadow-v1"


def _moved(T: np.ndarray, offset_root) -> np.ndarray:
    out = T.copy()
    out[:3, 3] += T[:3, :3] @ np.asarray(offset_root, float)
    return out


def _row(result) -> dict:
    return {"success": bool(result.success), "reason": result.reason,
            "penetration_mm": round(1e3 * result.penetration, 4),
            "displacement_mm": [None if np.isnan(d) else round(1e3 * d, 4) for d in result.displacements]}


def calibration_rows(preset: str) -> dict:
    scene = build_scene(get_hand("shadow"), CYLINDER, preset)
    T, q = wrapped_cylinder_grasp(scene)
    judge = ShakeTest(scene)
    cases = {"wrapped": T, "10cm_back": _moved(T, [0.0, 0.10, 0.0]),
             "4mm_in": _moved(T, [0.0, -0.004, 0.0]), "25mm_in": _moved(T, [0.0, -0.025, 0.0])}
    return {name: _row(judge(pose, q)) for name, pose in cases.items()}


def dataset_rows(preset: str, per_object: int, workers: int) -> dict:
    rows = {}
    for object_id in load_splits(DATA)["test"]:
        shard = read_shard(shard_path(DATA, object_id))
        picked = [*np.flatnonzero(shard.success)[:per_object], *np.flatnonzero(~shard.success)[:per_object]]
        results = judge_grasps(shard.grasp[[int(i) for i in picked]], object_id, preset,
                               backend="process" if workers > 1 else "serial", workers=workers)
        for i, result in zip(picked, results):
            rows[f"{object_id}#{int(i)}"] = _row(result)
    return rows


def record(args) -> None:
    out = {"mujoco": mujoco.__version__, "numpy": np.__version__, "per_object": args.per_object, "presets": {}}
    for preset in PRESETS:
        out["presets"][preset] = {"calibration": calibration_rows(preset),
                                  "dataset": dataset_rows(preset, args.per_object, args.workers)}
        passed = np.mean([r["success"] for r in out["presets"][preset]["dataset"].values()])
        print(f"mujoco {mujoco.__version__}, {preset}: {len(out['presets'][preset]['dataset'])} dataset grasps, "
              f"{100 * passed:.1f} % pass; calibration "
              + ", ".join(f"{k} {v['reason']}" for k, v in out["presets"][preset]["calibration"].items()))
    with atomic_write(args.out, "w") as f:
        json.dump(out, f, indent=1)


def _max_disp(row: dict) -> float:
    values = [d for d in row["displacement_mm"] if d is not None]
    return max(values) if values else float("nan")


def compare(args) -> int:
    a, b = (json.loads(Path(p).read_text()) for p in (args.a, args.b))
    print(f"mujoco {a['mujoco']} (A) against {b['mujoco']} (B)")
    changed = 0
    for preset in PRESETS:
        for part in ("calibration", "dataset"):
            ra, rb = a["presets"][preset][part], b["presets"][preset][part]
            keys = sorted(set(ra) & set(rb))
            differ = [k for k in keys if ra[k]["success"] != rb[k]["success"] or ra[k]["reason"] != rb[k]["reason"]]
            dd = np.array([abs(_max_disp(ra[k]) - _max_disp(rb[k])) for k in keys])
            dp = np.array([abs(ra[k]["penetration_mm"] - rb[k]["penetration_mm"]) for k in keys])
            pass_a = np.mean([ra[k]["success"] for k in keys])
            pass_b = np.mean([rb[k]["success"] for k in keys])
            print(f"  {preset:13s} {part:11s}: {len(keys) - len(differ)}/{len(keys)} verdicts agree; pass "
                  f"{100 * pass_a:.1f} % / {100 * pass_b:.1f} %; |max displacement change| median "
                  f"{np.nanmedian(dd):.3f} mm, max {np.nanmax(dd):.3f} mm; |penetration change| max {dp.max():.4f} mm")
            for k in differ:
                print(f"      {k}: {ra[k]['reason']} -> {rb[k]['reason']} "
                      f"(max displacement {_max_disp(ra[k]):.2f} -> {_max_disp(rb[k]):.2f} mm)")
            changed += len(differ)
    return 1 if changed else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="judge the fixed grasps under the installed MuJoCo")
    rec.add_argument("--out", required=True)
    rec.add_argument("--per-object", type=int, default=8, help="passing (and failing) grasps per test object")
    rec.add_argument("--workers", type=int, default=2)
    cmp = sub.add_parser("compare", help="compare two records")
    cmp.add_argument("a")
    cmp.add_argument("b")
    args = parser.parse_args()
    if args.command == "record":
        record(args)
        return 0
    return compare(args)


if __name__ == "__main__":
    sys.exit(main())

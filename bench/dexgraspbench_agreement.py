"""Does equigrasp's judge agree with the real DexGraspBench, grasp for grasp?

    python bench/dexgraspbench_agreement.py --dgb-python /work/dgb/venv/bin/python \
        --dgb-root /work/dgb/src --data datasets/shadow-v1 --split test --passing 6 --failing 4 \
        --bundled 40 --presets dexgraspbench,default --out runs/dgb-agreement.json

The labelled set:

* from ``--data``: per object of ``--split``, the first ``--passing`` grasps labelled passing and
  the first ``--failing`` labelled failing (shard order, so every run judges the same grasps),
  written in DexGraspBench's format by :func:`~equigrasp.sim.export.export_dexgraspbench`
  (pregrasp / squeeze from the preset's 0.9 / 1.1 rule where the grasp has none);
* ``--bundled N``: every k-th of DexGraspBench's own 400 BODex examples
  (``output/example_shadow/graspdata`` under ``--dgb-root``) so that N are taken, converted to
  equigrasp grasps by :func:`~equigrasp.sim.export.dexgraspbench_to_shadow` on objects built
  from the example's convex pieces, with their own pregrasp root pose (BODex moves the wrist
  while the fingers close; the judge moves it the same way).

DexGraspBench runs unchanged (``src/main.py task=eval``, one worker, the analytic force-closure
metrics switched off) in its own venv, given by ``--dgb-python`` or ``$DEXGRASPBENCH_PYTHON``
(its source folder: ``--dgb-root`` or ``$DEXGRASPBENCH_ROOT``). Without one the script says so
and exits 0 (a skip). Its result files are pickles; they are read by its own Python and handed
over as JSON. equigrasp's judge runs each preset of ``--presets`` serially (one process).

Printed and written to ``--out`` (JSON): per grasp both verdicts, DexGraspBench's reason
(``penetration`` at the pregrasp, ``moved`` >= 5 cm, ``turned`` >= 15 deg) and both penetrations
at the grasp pose; per preset and per part of the set the agreement, the confusion counts, both
pass rates and both mean penetrations.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = Path("output/example_shadow/graspdata")
_READ_RESULTS = r"""
import glob, json, os, sys
import numpy as np
root = sys.argv[1]
keys = ("succ_flag", "delta_pos", "delta_angle", "ho_pene", "self_pene", "obj_path", "obj_scale",
        "obj_pose", "pregrasp_qpos", "grasp_qpos", "squeeze_qpos")
out = {}
for p in sorted(glob.glob(os.path.join(root, "**", "*.npy"), recursive=True)):
    d = np.load(p, allow_pickle=True).item()
    out[os.path.relpath(p, root)[:-4]] = {k: np.asarray(d[k]).tolist() for k in keys if k in d}
json.dump(out, sys.stdout)
"""


def dataset_set(data: Path, split: str, passing: int, failing: int, work: Path):
    """Pick and export the dataset grasps: one (keys, names, object_id, obj, Grasp, labels) per object."""
    from equigrasp.data.dataset import load_splits
    from equigrasp.data.shards import read_shard, shard_path
    from equigrasp.objects import load_object
    from equigrasp.sim import export_dexgraspbench

    items = []
    for object_id in sorted(load_splits(data)[split]):
        shard = read_shard(shard_path(data, object_id))
        picked = [*np.flatnonzero(shard.success)[:passing], *np.flatnonzero(~shard.success)[:failing]]
        grasps = shard.grasp[[int(i) for i in picked]]
        obj = load_object(object_id)
        written = export_dexgraspbench(grasps, obj, work)
        keys = [str(path.relative_to(work / "graspdata"))[:-4] for path in written.grasp_files]
        items.append((keys, [f"{object_id}#{int(i)}" for i in picked], object_id, obj, grasps,
                      [bool(shard.success[i]) for i in picked]))
    return items


def link_bundled(dgb_root: Path, n: int, work: Path) -> list[str]:
    """Symlink every k-th bundled example (N in all) into ``work/graspdata``; their keys."""
    files = sorted((dgb_root / EXAMPLES).rglob("*.npy"))
    step = max(1, len(files) // max(n, 1))
    keys = []
    for f in files[::step][:n]:
        key = "bundled/" + str(f.relative_to(dgb_root / EXAMPLES))[:-4]
        target = work / "graspdata" / f"{key}.npy"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.symlink_to(f)
        keys.append(key)
    return keys


def bundled_set(dgb_root: Path, rows: dict, keys: list[str]):
    """equigrasp grasps and objects for the bundled examples (from the vectors DGB echoed back)."""
    from equigrasp.grasp import Grasp
    from equigrasp.hands import get_hand
    from equigrasp.sim.export import dexgraspbench_to_shadow, read_object_folder

    hand, groups = get_hand("shadow"), {}
    for key in keys:
        row = rows[key]
        if not np.allclose(row["obj_pose"], [0, 0, 0, 1, 0, 0, 0]):
            raise SystemExit(f"{key}: object pose {row['obj_pose']} is not the identity; not supported here")
        folder, scale = dgb_root / row["obj_path"], float(row["obj_scale"])
        name = f"dexgraspbench/{folder.name}@{scale:g}"
        if name not in groups:
            groups[name] = ([], read_object_folder(folder, scale, name=name), [])
        vectors = np.array([row["grasp_qpos"], row["pregrasp_qpos"], row["squeeze_qpos"]])
        rotation, translation, joints = dexgraspbench_to_shadow(hand, vectors)
        groups[name][0].append(key)
        groups[name][2].append(Grasp(hand="shadow", rotation=rotation[:1], translation=translation[:1],
                                     joints=joints[:1], joint_names=hand.joint_names, pregrasp_joints=joints[1:2],
                                     squeeze_joints=joints[2:3], pregrasp_rotation=rotation[1:2],
                                     pregrasp_translation=translation[1:2], object_id=name))
    return [(keys, keys, name, obj, Grasp.cat(grasps), [None] * len(keys))
            for name, (keys, obj, grasps) in groups.items()]


def run_dexgraspbench(python: str, dgb_root: Path, work: Path, *, reuse: bool = False) -> dict:
    """Run DexGraspBench's eval on ``work/agree_shadow/graspdata`` (``reuse``: read the results an
    earlier run left there instead); its results by grasp key."""
    command = [python, "src/main.py", "task=eval", "exp_name=agree", "hand=shadow", f"save_root={work}",
               "n_worker=1", "skip=False", "task.analytic_fc_metrics=null"]
    if not reuse:
        subprocess.run(command, cwd=dgb_root, check=True)
    out = subprocess.run([python, "-c", _READ_RESULTS, str(work / "agree_shadow" / "evaluation")],
                         cwd=dgb_root, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def dgb_reason(row: dict) -> str:
    if row["succ_flag"]:
        return "passed"
    if row["delta_pos"] >= 100:  # DexGraspBench's marker for "penetration > 1 cm at the pregrasp"
        return "penetration"
    return "moved" if row["delta_pos"] >= 0.05 else "turned"


def summarise(rows: list[dict], preset: str) -> dict:
    ours = np.array([r[preset]["success"] for r in rows], bool)
    dgb = np.array([r["dgb"]["success"] for r in rows], bool)
    return {
        "grasps": len(rows), "agreement": float((ours == dgb).mean()) if rows else float("nan"),
        "both_pass": int((ours & dgb).sum()), "ours_only": int((ours & ~dgb).sum()),
        "dgb_only": int((~ours & dgb).sum()), "both_fail": int((~ours & ~dgb).sum()),
        "pass_rate_ours": float(ours.mean()) if rows else float("nan"),
        "pass_rate_dgb": float(dgb.mean()) if rows else float("nan"),
        "penetration_mm_ours": float(np.mean([r[preset]["penetration_mm"] for r in rows])) if rows else float("nan"),
        "penetration_mm_dgb": float(np.mean([r["dgb"]["penetration_mm"] for r in rows])) if rows else float("nan"),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dgb-python", default=os.environ.get("DEXGRASPBENCH_PYTHON"))
    parser.add_argument("--dgb-root", default=os.environ.get("DEXGRASPBENCH_ROOT"))
    parser.add_argument("--data", default=str(REPO / "datasets" / "shadow-v1"))
    parser.add_argument("--split", default="test")
    parser.add_argument("--passing", type=int, default=6, help="labelled-passing grasps per object")
    parser.add_argument("--failing", type=int, default=4, help="labelled-failing grasps per object")
    parser.add_argument("--bundled", type=int, default=0, help="how many of DexGraspBench's own examples")
    parser.add_argument("--presets", default="dexgraspbench,default")
    parser.add_argument("--work", default=None, help="scratch folder (default: a fresh one under runs/)")
    parser.add_argument("--reuse", action="store_true",
                        help="take DexGraspBench's verdicts from an earlier run in --work (same set arguments)")
    parser.add_argument("--out", default=str(REPO / "runs" / "dgb-agreement.json"))
    args = parser.parse_args()
    if not args.dgb_python or not args.dgb_root:
        print("SKIP: no DexGraspBench venv; pass --dgb-python PATH --dgb-root DIR "
              "(or set DEXGRASPBENCH_PYTHON and DEXGRASPBENCH_ROOT)")
        return 0
    from equigrasp.sim import judge_grasps

    torch.set_num_threads(1)
    dgb_root = Path(args.dgb_root).resolve()
    work = Path(args.work or REPO / "runs" / f"dgb-agreement-{time.strftime('%Y%m%d-%H%M%S')}").resolve()
    export_root = work / "agree_shadow"
    if not args.reuse:
        shutil.rmtree(export_root, ignore_errors=True)
    items = dataset_set(Path(args.data), args.split, args.passing, args.failing, export_root)
    bundled_keys = (link_bundled(dgb_root, args.bundled, export_root) if args.bundled and not args.reuse
                    else sorted(str(p.relative_to(export_root / "graspdata"))[:-4]
                                for p in (export_root / "graspdata" / "bundled").rglob("*.npy")))
    t0 = time.time()
    dgb = run_dexgraspbench(args.dgb_python, dgb_root, work, reuse=args.reuse)
    print(f"DexGraspBench: {len(dgb)} grasps in {time.time() - t0:.0f} s")
    items += bundled_set(dgb_root, dgb, bundled_keys)

    presets = [p for p in args.presets.split(",") if p]
    rows = []
    for keys, names, object_id, obj, grasps, labels in items:
        for key, name, label in zip(keys, names, labels):
            d = dgb[key]
            rows.append({"grasp": name, "object": object_id, "part": "bundled" if label is None else "dataset",
                         "label": label, "dgb": {"success": bool(d["succ_flag"]), "reason": dgb_reason(d),
                                                 "delta_pos_mm": 1e3 * float(d["delta_pos"]),
                                                 "delta_angle_deg": float(d["delta_angle"]),
                                                 "penetration_mm": 1e3 * float(d["ho_pene"])}})
    t0 = time.time()
    for preset in presets:
        results = [r for _, _, _, obj, grasps, _ in items for r in judge_grasps(grasps, obj, preset, backend="serial")]
        for row, result in zip(rows, results):
            row[preset] = {"success": bool(result.success), "reason": result.reason,
                           "penetration_mm": 1e3 * float(result.penetration)}
    print(f"equigrasp ({', '.join(presets)}): {len(rows)} grasps in {time.time() - t0:.0f} s")

    parts = {"all": rows, **{p: [r for r in rows if r["part"] == p] for p in ("dataset", "bundled")}}
    labelled = [r for r in rows if r["label"] is not None]
    parts.update({"labelled_pass": [r for r in labelled if r["label"]],
                  "labelled_fail": [r for r in labelled if not r["label"]]})
    summary = {p: {part: summarise(rs, p) for part, rs in parts.items() if rs} for p in presets}
    print(f"{'preset':14s} {'part':14s} {'n':>4s} {'agree':>6s} {'both+':>5s} {'ours':>5s} {'dgb':>5s} "
          f"{'both-':>5s} {'pass ours':>9s} {'pass dgb':>8s} {'pen ours':>8s} {'pen dgb':>7s}")
    for preset, by_part in summary.items():
        for part, s in by_part.items():
            print(f"{preset:14s} {part:14s} {s['grasps']:4d} {100 * s['agreement']:5.1f}% {s['both_pass']:5d} "
                  f"{s['ours_only']:5d} {s['dgb_only']:5d} {s['both_fail']:5d} {100 * s['pass_rate_ours']:8.1f}% "
                  f"{100 * s['pass_rate_dgb']:7.1f}% {s['penetration_mm_ours']:7.2f}mm {s['penetration_mm_dgb']:6.2f}mm")
    reasons = {}
    for r in rows:
        reasons[r["dgb"]["reason"]] = reasons.get(r["dgb"]["reason"], 0) + 1
    print("DexGraspBench reasons:", reasons)
    out = {"command": " ".join(sys.argv), "summary": summary, "dgb_reasons": reasons, "grasps": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

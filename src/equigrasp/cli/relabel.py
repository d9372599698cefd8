"""``equigrasp relabel DIR --preset P``: add (or remake, when stale) a shake-test preset's verdict for
every stored candidate of a dataset folder, without synthesising
(:func:`equigrasp.data.labels.relabel_dataset`)."""

from __future__ import annotations

import argparse
import json


def run(args: argparse.Namespace) -> int:
    import shlex

    from equigrasp.data.labels import relabel_dataset

    command = shlex.join(["equigrasp", *args.argv])
    done = relabel_dataset(args.dataset, args.preset, workers=args.workers, backend=args.backend,
                           address=args.address, command=command)
    from equigrasp.data.card import dataset_stats

    stats = dataset_stats(args.dataset)
    judged = stats["judges"].get(args.preset, {})
    if args.json:
        print(json.dumps({"dataset": args.dataset, "preset": args.preset, "relabelled": done["relabelled"],
                          "current": done["current"], "grasps_judged": done["grasps"],
                          "seconds": round(done["seconds"], 3), "candidates": stats["candidates"],
                          "pass_rate": stats["pass_rate"], f"pass_rate_{args.preset}": judged.get("pass_rate"),
                          "estimated": judged.get("estimated")}))
        return 0
    speed = f", {done['grasps'] / done['seconds']:.2f} grasps/s" if done["grasps"] else ""
    print(f"{done['relabelled']} shards relabelled with {args.preset} ({done['grasps']} grasps in "
          f"{done['seconds']:.0f} s{speed}), {done['current']} already current -> {args.dataset}")
    if judged.get("pass_rate") is not None:
        print(f"pass rate of all {stats['candidates']} candidates: {100 * stats['pass_rate']:.1f} % under the "
              f"dataset's judge, {'about ' if judged['estimated'] else ''}{100 * judged['pass_rate']:.1f} % under "
              f"{args.preset}; `equigrasp card {args.dataset}` shows both")
    return 0


def add_parser(sub) -> None:
    from equigrasp.parallel import BACKENDS
    from equigrasp.sim import preset_names

    p = sub.add_parser("relabel", help="add a shake-test preset's verdict to every stored candidate of a dataset")
    p.add_argument("dataset", help="dataset folder (made by `equigrasp synth`); only its shards and index are written")
    p.add_argument("--preset", required=True, choices=preset_names(),
                   help="shake-test preset whose verdict to add (judge_<preset>); shards whose verdict was made by "
                   "this version of it are skipped, those made by another are remade")
    p.add_argument("--workers", type=int, default=None, help="processes, one shard each (default: all CPUs)")
    p.add_argument("--backend", default="process", choices=BACKENDS,
                   help="serial, process (default: a local pool) or ray (equigrasp[distributed])")
    p.add_argument("--address", default=None, help="Ray cluster address (--backend ray; default: local Ray)")
    p.add_argument("--json", action="store_true", help="one JSON summary on stdout (progress stays on stderr)")
    p.set_defaults(run=run)

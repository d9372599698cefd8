"""``equigrasp synth``: synthesise and judge grasps, one dataset shard per object
(:func:`equigrasp.data.synthesis.runner.run_synthesis`)."""

from __future__ import annotations

import argparse
import json

from equigrasp.errors import InvalidInputError


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import shlex

    from equigrasp.data.synthesis.config import synthesis_preset
    from equigrasp.data.synthesis.runner import run_synthesis

    config = synthesis_preset(args.preset)
    changes = {k: v for k, v in (("batch_size", args.batch_size), ("iterations", args.iterations)) if v is not None}
    config = dataclasses.replace(config, **changes)
    if args.target_passed is not None and args.max_rounds == 1:
        raise InvalidInputError("--target-passed needs --max-rounds > 1 (one round is one batch: nothing to stop early)")
    command = shlex.join(["equigrasp", *args.argv])
    index = run_synthesis(args.hand, args.objects, args.out, config=config, seed=args.seed, judge=args.judge,
                          judge_name=args.judge_name,
                          target_passed=args.target_passed, max_rounds=args.max_rounds, keep_failed=args.keep_failed,
                          scales=_scales(args.scales), also_judge=_also_judge(args.also_judge),
                          splits_from=args.splits_from, flywheel_from=args.flywheel_from, device=args.device,
                          only=_names(args.only), workers=args.workers,
                          ray_address=args.ray_address, info={"command": command, "preset": args.preset})
    objects = index["objects"].values()
    kept, passed = sum(o["grasps"] for o in objects), sum(o["passed"] for o in objects)
    candidates = sum(o["candidates"] for o in objects)
    if args.json:
        print(json.dumps({"out": args.out, "hand": args.hand, "objects": len(index["objects"]),
                          "candidates": candidates, "grasps": kept, "passed": passed}))
    else:
        print(f"{len(index['objects'])} objects, {passed}/{candidates} candidates passed the judge"
              + (f", {kept} grasps kept" if kept != candidates else "") + f" -> {args.out}")
    return 0


def _scales(text: str | None) -> list[float]:
    try:
        return [float(item) for item in _names(text)]
    except ValueError:
        raise InvalidInputError(f"--scales takes comma-separated numbers like 0.80,1.25, got {text!r}") from None


def _also_judge(text: str | None) -> list[str] | None:
    """``--also-judge``: None (not given: run_synthesis's default), [] for ``none``, else the names."""
    if text is None:
        return None
    return [] if text.strip().lower() == "none" else _names(text)


def _names(text: str | None) -> list[str]:
    return [item.strip() for item in (text or "").split(",") if item.strip()]


def add_parser(sub) -> None:
    from equigrasp.eval.judges import judge_names

    p = sub.add_parser("synth", help="synthesise and judge grasps, one dataset shard per object")
    p.add_argument("--hand", required=True, help="hand name (see `equigrasp hands`)")
    p.add_argument("--objects", required=True,
                   help="comma-separated object ids, set names (all of a set) or SET:N (N of a set)")
    p.add_argument("--out", required=True, help="dataset folder; a rerun skips the objects already done")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: all CPUs)")
    p.add_argument("--ray-address", default=None,
                   help="run as Ray tasks: 'local' or a cluster address (equigrasp[distributed])")
    p.add_argument("--preset", default="fast", help="synthesis config: fast (default; the v1 datasets'), quick (about twice the validated "
                   "grasps per second), flywheel (quick from step 500, started from --flywheel-from's grasps, judging "
                   "energy <= 3 only), dexgraspnet (DexGraspNet's own schedule)")
    p.add_argument("--batch-size", type=int, default=None, help="candidates per object (preset's)")
    p.add_argument("--iterations", type=int, default=None, help="annealing steps (preset's)")
    p.add_argument("--target-passed", type=int, default=None,
                   help="per object, synthesise rounds of --batch-size until this many passed the judge")
    p.add_argument("--max-rounds", type=int, default=1, help="at most this many rounds per object (1)")
    p.add_argument("--keep-failed", type=int, default=None, metavar="K",
                   help="keep every passing candidate but only the first K failing ones per object (default: all)")
    p.add_argument("--seed", type=int, default=0, help="base seed (each object's is derived from it)")
    p.add_argument("--judge-name", default=None, choices=judge_names(),
                   help="judge whose verdict labels the candidates (labels/success), as `equigrasp eval --judge`: "
                   "shake (the shake test), lift (the lift test of parallel-jaw grasps) (default: lift for panda, "
                   "shake for the dexterous hands, whose only choice it is)")
    p.add_argument("--judge", default="default", help="shake-test preset: default, dexgraspbench")
    p.add_argument("--also-judge", default=None, metavar="PRESETS",
                   help="comma-separated further shake-test presets; each candidate's verdict is metric judge_<preset> "
                   "(default: every preset but --judge for a new folder, so each candidate carries both the default "
                   "and the dexgraspbench verdict; the folder's own presets on a resume; 'none' for none)")
    p.add_argument("--scales", default=None, metavar="S1,S2",
                   help="also build every object at these scales (ids <set>/<key>@0.80); objects outside the hand's "
                   "graspable range are left out")
    p.add_argument("--splits-from", default=None, metavar="DIR",
                   help="an earlier dataset whose objects keep their split (test stays test); splits over base "
                   "objects with nested training subsets (subsets.json)")
    p.add_argument("--flywheel-from", default=None, metavar="DIR",
                   help="start candidates from the passing grasps of DIR's training objects (the same object at another "
                   "scale, else the nearest ones), with --preset flywheel")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help="make only these splits or subsets of the folder this run (e.g. train_150 or test,val); "
                        "such a run may use another --preset or --flywheel-from than the folder's other runs")
    p.add_argument("--device", default="cpu", help="where the dexterous optimiser runs: cpu (default, the reference) "
                   "or cuda[:N] (then --workers 1 and a larger --batch-size)")
    p.add_argument("--json", action="store_true", help="one JSON summary on stdout (progress stays on stderr)")
    p.set_defaults(run=run)

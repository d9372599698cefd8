"""Dataset cards: the figures of a dataset folder, measured from its shards, as Markdown.

``equigrasp card DIR --name NAME --out docs/datasets/NAME.md``. Every figure comes from the
shards themselves (what was kept, with the judge's labels), so a card can be regenerated after a
rebuild or a resumed build and always describes the files next to it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from equigrasp.data.shards import finished_objects, load_index, read_shard
from equigrasp.metrics.diversity import joint_std, rotation_diversity_deg


def dataset_stats(root: str | Path) -> dict:
    """Per-object and total figures of the dataset at ``root`` (see :func:`dataset_card`)."""
    root = Path(root)
    index = load_index(root)
    splits = _splits(root)
    rows, passing_penetration, passing_q1, both = [], [], [], {}
    for object_id, path in sorted(finished_objects(root).items()):  # the shards, not a stale index
        shard = read_shard(path, validate=False)
        ok = shard.success
        passed = shard.grasp[np.flatnonzero(ok).tolist()]
        m = shard.metrics
        if "penetration" in m:
            passing_penetration.append(m["penetration"][ok])
        if "q1" in m:
            passing_q1.append(m["q1"][ok])
        for preset, verdict in shard.judge_verdicts().items():  # every passing row is kept, so this is exact
            both[preset] = both.get(preset, 0) + int((verdict & ok).sum())
        rows.append({
            "object_id": object_id, "split": splits.get(object_id, "-"), "candidates": shard.candidates,
            "kept": len(ok), "passed": int(ok.sum()), "keep_failed": shard.attrs.get("keep_failed"),
            "penetration_mm": 1000 * _mean(m.get("penetration"), ok),
            "penetration_max_mm": 1000 * _max(m.get("penetration"), ok),
            "q1_positive": _mean(None if "q1" not in m else (m["q1"] > 0).astype(float), ok),
            "joint_std_rad": joint_std(passed.joints) if len(passed) else math.nan,
            "rotation_diversity_deg": rotation_diversity_deg(passed.rotation) if len(passed) else math.nan,
            "core_seconds": float(shard.attrs.get("seconds", math.nan)),
            "rounds": shard.attrs.get("rounds", 1),
            "reasons": shard.reason_counts(),
            "judge_passed": shard.judge_counts(),
            "judge_estimate": shard.judge_estimates(),
            "stale": _stale_presets(shard),
            "skipped": shard.attrs.get("skipped"),
        })
    candidates = sum(r["candidates"] for r in rows)
    passed = sum(r["passed"] for r in rows)
    all_pen = np.concatenate(passing_penetration) if passing_penetration else np.zeros(0)
    return {"info": index.get("info", {}), "objects": rows, "candidates": candidates, "passed": passed,
            "kept": sum(r["kept"] for r in rows),
            "keep_failed": sorted({r["keep_failed"] for r in rows if r["keep_failed"] is not None}),
            "pass_rate": passed / candidates if candidates else math.nan,
            "penetration_mm": 1000 * float(all_pen.mean()) if len(all_pen) else math.nan,
            "q1_positive": _positive_fraction(passing_q1),
            "core_seconds": float(np.nansum([r["core_seconds"] for r in rows])),
            "judges": _judge_totals(rows, both, candidates, passed),
            "subsets": _subset_counts(root),
            "split_counts": {s: sum(1 for r in rows if r["split"] == s) for s in ("train", "val", "test")}}


def _judge_totals(rows: list[dict], both: dict[str, int], candidates: int, passed: int) -> dict:
    """Per further judge (metric ``judge_<preset>``): candidates that passed it (None where a shard
    thinned before the counts were recorded hides them), their share of all candidates
    (``estimated`` where a verdict added after thinning makes it an estimate,
    :meth:`~equigrasp.data.shards.Shard.judge_estimates`), the share of the main test's passes
    that pass it too, and the objects whose verdicts are stale (another version of the preset)."""
    totals = {}
    for preset in sorted(both):
        kept = [r for r in rows if r["kept"]]
        known = all(r["judge_passed"] is not None and preset in r["judge_passed"] for r in kept)
        estimates = [r["judge_estimate"].get(preset) for r in kept]
        if known:
            n = sum(r["judge_passed"][preset] for r in kept)
        else:
            n = sum(estimates) if all(e is not None for e in estimates) else None
        totals[preset] = {"passed": n, "pass_rate": n / candidates if n is not None and candidates else None,
                          "estimated": not known and n is not None,
                          "of_passed": both[preset] / passed if passed else math.nan,
                          "stale": [r["object_id"] for r in kept if preset in r["stale"]]}
    return totals


def _stale_presets(shard) -> list[str]:
    """The shake-test presets whose ``judge_*`` verdicts in ``shard`` another version of the preset
    made (or an unrecorded one)."""
    from equigrasp.data.labels import stale_reasons
    from equigrasp.sim import preset_names

    return [p for p in shard.judge_verdicts() if p in preset_names() and stale_reasons(shard, p)]


def _subset_counts(root: Path) -> dict[str, tuple[int, int]] | None:
    """``subsets.json``'s subsets: name -> (base objects, instances), or None without the file."""
    if not (root / "subsets.json").is_file():
        return None
    from equigrasp.data.splits import group_by_base, load_subsets

    return {name: (len(group_by_base(ids)), len(ids)) for name, ids in load_subsets(root).items()}


def _parts(info: dict) -> list[str]:
    """A paragraph on the parts of a folder built by ``synth --only`` runs (none: nothing)."""
    parts = info.get("parts") or []
    if not parts:
        return []
    said = "; ".join(f"`--only {','.join(p['only'])}`: {_how(p)}" for p in parts)
    return [f"Parts (`synth --only`, `index.json` `info.parts`; each shard records its own config): {said}; "
            f"the other objects: {_how(info)}.", ""]


def _how(options: dict) -> str:
    source = options.get("flywheel_from")
    return f"preset `{options.get('preset') or '?'}`" + (f", flywheel from `{source}`" if source else "")


def dataset_card(root: str | Path, name: str, *, rebuild_command: str | None = None,
                 wall_seconds: float | None = None, notes: str = "") -> str:
    """The Markdown card of the dataset at ``root``."""
    s = dataset_stats(root)
    info = s["info"]
    commands = [rebuild_command] if rebuild_command else info.get("commands") or [info.get("command", "(not recorded)")]
    lines = [f"# {name}", "",
             f"Hand `{info.get('hand', '?')}`; {len(s['objects'])} objects; {s['candidates']} candidates judged, "
             f"{s['passed']} passed {_test_name(info)} "
             f"(pass rate of raw candidates {100 * s['pass_rate']:.1f} %). {_kept_sentence(s)}", "",
             ("Rebuild (a rerun resumes: finished objects are skipped):" if len(commands) == 1 else
              "Rebuild with these commands, in this order (each resumes where the folder stands; finished "
              "objects are skipped or topped up):"), "", "```", *commands, "```", "", *_parts(info),
             f"Build time: {s['core_seconds'] / 3600:.2f} core-hours of synthesis + judging"
             + (f", {wall_seconds / 3600:.2f} h wall" if wall_seconds else "") + ".", "",
             f"Splits (object level, `splits.json`): train {s['split_counts']['train']}, "
             f"val {s['split_counts']['val']}, test {s['split_counts']['test']} objects.", "",
             f"Passing grasps: mean penetration {s['penetration_mm']:.2f} mm ({_penetration_name(info)})"
             + ("." if s["q1_positive"] is None else
                f"; Q1 > 0 for {100 * s['q1_positive']:.0f} % of them (Ferrari-Canny of the synthesised pose's "
                "contacts within 5 mm, one per finger and the palm, before the judge closes the hand)."), ""]
    for preset, j in s["judges"].items():
        if j["pass_rate"] is None:
            rate = ""
        elif j["estimated"]:
            rate = (f"passes about {100 * j['pass_rate']:.1f} % of all candidates (about {j['passed']:.0f}, estimated: "
                    "its verdicts were added after the failing candidates were thinned, so the kept ones, a uniform "
                    "sample, stand for the rest); ")
        else:
            rate = f"passes {100 * j['pass_rate']:.1f} % of all candidates ({j['passed']}); "
        lines += [f"The `{preset}` shake test (metric `judge_{preset}`) {rate}{100 * j['of_passed']:.1f} % of the "
                  f"grasps that passed {_short_test_name(info)} pass it too.", ""]
        if j["stale"]:
            lines += [f"The `{preset}` verdicts of {len(j['stale'])} of {len(s['objects'])} objects were made by another "
                      f"version of the preset (or an unrecorded one); `equigrasp relabel DIR --preset {preset}` "
                      "remakes them.", ""]
    dropped = info.get("out_of_range") or {}
    if dropped.get("count"):
        r = dropped["range_m"]
        lines += [f"Left out as outside the hand's graspable range (longest extent {1000 * r['min_longest']:.0f}-"
                  f"{1000 * r['max_longest']:.0f} mm, shortest at most {1000 * r['max_shortest']:.0f} mm): "
                  f"{dropped['count']} objects, " + ", ".join(f"{n} with {why}" for why, n in dropped["reasons"].items())
                  + " (index.json `info.out_of_range` lists them).", ""]
    if s["subsets"]:
        lines += ["Nested training subsets for a scaling curve (`subsets.json`, each holding every scale of its "
                  "base objects and the smaller subsets): "
                  + ", ".join(f"`{name}` {bases} objects ({n} instances)" for name, (bases, n) in s["subsets"].items())
                  + ".", ""]
    if notes:
        lines += [notes, ""]
    judges = list(s["judges"])
    lines += ["| object | split | candidates | passed | " + "".join(f"passed {p} | " for p in judges)
              + "pen. mean / max (mm) | Q1 > 0 | joint std (rad) | rot. div. (deg) | rounds | core s |",
              "|---|---|---|---|" + "---|" * len(judges) + "---|---|---|---|---|---|"]
    for r in s["objects"]:
        lines.append(f"| `{r['object_id']}` | {r['split']} | {r['candidates']} | {r['passed']} | "
                     + "".join(f"{_count(r, p)} | " for p in judges) +
                     f"{_fmt(r['penetration_mm'])} / {_fmt(r['penetration_max_mm'])} | "
                     f"{_fmt(100 * r['q1_positive'], 0)} % | {_fmt(r['joint_std_rad'], 3)} | "
                     f"{_fmt(r['rotation_diversity_deg'], 1)} | {r['rounds']} | {_fmt(r['core_seconds'], 0)} |")
    skipped = [r for r in s["objects"] if r["skipped"]]
    if skipped:
        lines += ["", f"Objects without candidates ({len(skipped)}):", ""]
        lines += [f"- `{r['object_id']}`: {r['skipped']}" for r in skipped]
    few = [r["object_id"] for r in s["objects"] if r["passed"] < 100 and not r["skipped"]]
    if few:
        lines += ["", f"Objects with fewer than 100 passing grasps ({len(few)}): "
                  + ", ".join(f"`{o}`" for o in few) + "."]
    return "\n".join(lines) + "\n"


def _count(row: dict, preset: str) -> str:
    """A per-object count of a further judge's passes: exact, ``~N`` estimated, or ``-``."""
    exact = (row["judge_passed"] or {}).get(preset)
    if exact is not None:
        return str(exact)
    estimate = row["judge_estimate"].get(preset)
    return "-" if estimate is None else f"~{estimate:.0f}"


def _kept_sentence(s: dict) -> str:
    labels = "labelled (`labels/success`, `labels/reason`), with its metrics"
    if not s["keep_failed"]:
        return f"Every candidate is kept, {labels}."
    limit = " or ".join(str(k) for k in s["keep_failed"])
    return (f"The shards keep {s['kept']} of them, each {labels}: every passing candidate and, of the failing "
            f"ones, the first {limit} of each object in synthesis order (candidates are drawn independently, so "
            "these are an unbiased sample of the failing ones). Counts, pass rates and judge reasons here are of "
            "every candidate judged; the other figures are of the grasps kept.")


def _test_name(info: dict) -> str:
    if info.get("hand") == "panda":
        return ("the gravity-on lift-and-shake test (`equigrasp.sim.lift`; the shared judge's verdict is "
                f"metric `judge_{info.get('judge', 'default')}`)")
    return f"the `{info.get('judge', 'default')}` shake test"


def _short_test_name(info: dict) -> str:
    return "the lift test" if info.get("hand") == "panda" else f"the `{info.get('judge', 'default')}` test"


def _penetration_name(info: dict) -> str:
    if info.get("hand") == "panda":
        return "hand-object penetration in the open pregrasp pose, the antipodal sampler's collision check"
    return "deepest hand surface point inside the exact object mesh, the metric of `equigrasp eval`"


def _splits(root: Path) -> dict[str, str]:
    if not (root / "splits.json").is_file():
        return {}
    from equigrasp.data.dataset import load_splits

    return {object_id: split for split, ids in load_splits(root).items() for object_id in ids}


def _positive_fraction(parts: list[np.ndarray]) -> float | None:
    values = np.concatenate(parts) if parts else np.zeros(0)
    return float((values > 0).mean()) if len(values) else None


def _mean(values, mask) -> float:
    if values is None or not mask.any():
        return math.nan
    return float(np.mean(np.asarray(values)[mask]))


def _max(values, mask) -> float:
    if values is None or not mask.any():
        return math.nan
    return float(np.max(np.asarray(values)[mask]))


def _fmt(value: float, digits: int = 2) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"

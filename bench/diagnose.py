"""Which stage of a GeoDexGrasp model limits it? The diagnostic ladder, and subsets for memorisation.

    python bench/diagnose.py ladder --model runs/gdg/model --data datasets/shadow-v1 \
        --objects train:6,test:6 --n 32 [--rows full,oracle_rotation,...] [--out ladder.json]
    python bench/diagnose.py subset --data datasets/shadow-v1 --objects household/cup --out /tmp/mem1

``ladder`` judges (shake test, ``--preset``, with the success under ``--also-judge``, by default
``dexgraspbench``, beside it) grasps from each rung on the first K objects of
each named split (those with passing grasps, sorted by id), ``--n`` grasps an object. Every
oracle takes the object's passing dataset grasps in shard order (cycled to ``--n``):

=================  ========================================================================
row                grasps
=================  ========================================================================
full               the model: IPDF rotations, then stage 3
oracle_rotation    the dataset's wrist rotations, stage 3 places the hand and the fingers
oracle_rt          the dataset's rotations and translations, stage 3's joints (inpainting)
mean_joints        the dataset's rotations and translations, the normaliser's mean joints
geometric          rotations from geometry alone (palm against the inward normal at a
                   random hull point, random roll about it), then stage 3
retrieval          no learning: the nearest training object's passing grasps (by sorted
                   principal extents), moved by centroid and principal axes onto the object
retrieval_ranked   no learning: the 3 nearest training objects' passing grasps (64 each) under
                   the 4 sign choices of the axes, the n of lowest synthesis energy on the cloud
dataset            the dataset's own passing grasps (what the rungs aim at)
=================  ========================================================================

``--refine STEPS`` adds each row refined (:func:`equigrasp.methods.refine.refine`). Prints a
Markdown table (success, clean success: penetration <= 5 mm, mean penetration) per split and
writes every figure to ``--out``.

``subset`` writes a dataset folder that holds only the given objects of ``--data`` (their shards
linked, not copied) with every one of them in train and val: the memorisation runs train on it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from equigrasp._io import atomic_write
from equigrasp.data.dataset import ObjectClouds, load_splits
from equigrasp.data.shards import load_index, read_shard, shard_path, write_index
from equigrasp.data.synthesis.flywheel import align_grasps, principal_frame
from equigrasp.data.synthesis.init import hull_surface_samples, rotation_between
from equigrasp.geometry.so3 import exp
from equigrasp.grasp import Grasp
from equigrasp.objects import load_object
from equigrasp.sim import judge_grasps

ROWS = ("full", "oracle_rotation", "oracle_rt", "mean_joints", "geometric", "geometric_ipdf", "mixed", "retrieval",
        "retrieval_ranked", "retrieval_evaluator", "dataset")
PROPOSALS = 16  # geometric rotations per sample that the IPDF chooses among (row geometric_ipdf)
CLEAN_MM = 5.0


# ------------------------------------------------------------------------------------ inputs
def passing(data: Path, object_id: str) -> Grasp:
    shard = read_shard(shard_path(data, object_id))
    return shard.grasp[np.flatnonzero(shard.success).tolist()]


def cycled(grasp: Grasp, n: int) -> Grasp:
    return grasp[[i % len(grasp) for i in range(n)]]


def pick_objects(data: Path, spec: str) -> dict[str, list[str]]:
    """``train:6,test:6`` -> the first 6 ids (sorted) with passing grasps of each split."""
    index, splits, out = load_index(data)["objects"], load_splits(data), {}
    for item in spec.split(","):
        split, _, count = item.partition(":")
        ids = [i for i in sorted(splits[split]) if index.get(i, {}).get("passed", 0) > 0]
        out[split] = ids[:int(count)] if count else ids
    return out


# ------------------------------------------------------------------------------------ the rungs
class Ladder:
    def __init__(self, model, data: Path, n: int, seed: int = 0):
        self.model, self.data, self.n, self.seed = model, data, n, seed
        self.clouds = ObjectClouds(None, model.config.num_points)
        index = load_index(data)["objects"]
        self.train_ids = [i for i in load_splits(data)["train"] if index.get(i, {}).get("passed")]
        self._frames: dict[str, tuple] = {}
        self._passing: dict[str, Grasp] = {}

    def passing(self, object_id: str) -> Grasp:
        """The object's passing dataset grasps, read once."""
        if object_id not in self._passing:
            self._passing[object_id] = passing(self.data, object_id)
        return self._passing[object_id]

    def cloud(self, object_id: str) -> torch.Tensor:
        points, normals = self.clouds.full(object_id)
        return torch.cat([points, normals], dim=1)

    def generator(self, object_id: str, row: str) -> torch.Generator:
        return torch.Generator().manual_seed(self.seed + sum(map(ord, object_id + row)))

    def grasps(self, row: str, object_id: str) -> Grasp:
        n, model = self.n, self.model
        g = self.generator(object_id, row)
        if row == "full":
            return model.sample(self.cloud(object_id), n, generator=g)
        if row == "dataset":
            return cycled(self.passing(object_id), n)
        if row == "retrieval":
            return self.retrieval(object_id)
        if row == "retrieval_ranked":
            return self.retrieval_ranked(object_id)
        if row == "retrieval_evaluator":
            return self.retrieval_ranked(object_id, by="evaluator")
        if row == "geometric":
            return model.sample(self.cloud(object_id), n, generator=g, rotation=self.geometric_rotations(object_id, g))
        if row == "geometric_ipdf":
            return model.sample(self.cloud(object_id), n, generator=g, rotation=self.ipdf_chosen(object_id, g))
        if row == "mixed":  # half the IPDF's own rotations, half geometric ones
            half = n // 2
            ipdf = self.ipdf_rotations(object_id, n - half, g)
            R = torch.cat([ipdf, self.geometric_rotations(object_id, g, half)])
            return model.sample(self.cloud(object_id), n, generator=g, rotation=R)
        truth = cycled(self.passing(object_id), n)
        R = truth.rotation.float()
        if row == "oracle_rotation":
            return model.sample(self.cloud(object_id), n, generator=g, rotation=R)
        if row == "oracle_rt":
            return model.sample(self.cloud(object_id), n, generator=g, rotation=R, translation=truth.translation.float())
        if row == "mean_joints":
            mean = model.normalizer.unnormalize(torch.zeros(1, model.config.pose_dim))[:, 3:]
            return Grasp(truth.hand, R, truth.translation.float(), mean.expand(n, -1).clone(), truth.joint_names)
        raise ValueError(f"unknown row {row!r}; rows: {', '.join(ROWS)}")

    def geometric_rotations(self, object_id: str, generator: torch.Generator, n: int | None = None) -> torch.Tensor:
        """Palm along the inward normal of a random point of the convex hull, random roll."""
        n = self.n if n is None else n
        hand = self.model.hand
        _, normals = hull_surface_samples(load_object(object_id), n, generator)
        palm = hand.palm_normal.double()
        roll = (torch.rand(n, generator=generator, dtype=torch.float64) * 2 - 1) * torch.pi
        R = rotation_between(palm, -normals.double()) @ exp(palm[None] * roll[:, None])
        return R.float()

    def ipdf_inputs(self, object_id: str) -> torch.Tensor:
        """The IPDF's conditioning xi for the object's cloud (the points the model samples from)."""
        model = self.model
        points = self.cloud(object_id)[None, :model.config.num_points, :3]
        features = model.features(points)
        return model.xi(features, model.directions(features, points))

    @torch.no_grad()
    def ipdf_rotations(self, object_id: str, n: int, generator: torch.Generator) -> torch.Tensor:
        return self.model.ipdf.sample(self.ipdf_inputs(object_id), None, n, generator=generator)[0]

    @torch.no_grad()
    def ipdf_chosen(self, object_id: str, generator: torch.Generator) -> torch.Tensor:
        """Each sample's rotation drawn from PROPOSALS geometric ones by the IPDF's density (the
        geometry says where the palm can face the object, the IPDF which of those it has seen)."""
        proposals = self.geometric_rotations(object_id, generator, self.n * PROPOSALS)
        logits = self.model.ipdf(self.ipdf_inputs(object_id), None, proposals)[0].view(self.n, PROPOSALS)
        pick = torch.multinomial(torch.softmax(logits.double(), dim=-1), 1, generator=generator)[:, 0]
        return proposals.view(self.n, PROPOSALS, 3, 3)[torch.arange(self.n), pick]

    def evaluator(self):
        if not hasattr(self, "_evaluator"):
            from equigrasp.pretrained import load_evaluator, shipped_evaluator

            self._evaluator = load_evaluator(shipped_evaluator(self.model.config.hand))
        return self._evaluator

    def frame(self, object_id: str) -> tuple:
        if object_id not in self._frames:
            self._frames[object_id] = principal_frame(self.clouds.full(object_id)[0].double().numpy())
        return self._frames[object_id]

    def nearest_train(self, object_id: str, k: int) -> list[str]:
        """The k training objects (not ``object_id``) whose sorted principal extents are nearest."""
        extents = self.frame(object_id).extents
        candidates = [i for i in self.train_ids if i != object_id]
        return sorted(candidates, key=lambda i: float(np.abs(np.log(self.frame(i).extents / extents)).sum()))[:k]

    def moved(self, source: Grasp, source_id: str, object_id: str, flip=(1.0, 1.0, 1.0)) -> Grasp:
        """``source`` (grasps of ``source_id``) moved onto ``object_id`` by centroids and principal
        axes (axis signs times ``flip``, a proper rotation when the flips multiply to 1)."""
        return align_grasps(source, self.frame(source_id), self.frame(object_id), flip)

    def retrieval(self, object_id: str) -> Grasp:
        nearest = self.nearest_train(object_id, 1)[0]
        return self.moved(cycled(self.passing(nearest), self.n), nearest, object_id)

    def retrieval_ranked(self, object_id: str, by: str = "energy") -> Grasp:
        """The 3 nearest training objects, each under the 4 sign choices of the principal axes, up
        to 64 passing grasps each; the n with the lowest synthesis energy against the cloud (``by``
        "evaluator": the n the hand's shipped grasp evaluator rates likeliest to pass, the ranking
        `sample` uses, so that retrieval is compared with the model on equal terms)."""
        from equigrasp.methods.refine import energy_scores

        pool = []
        for source_id in self.nearest_train(object_id, 3):
            source = self.passing(source_id)
            source = source[list(range(min(64, len(source))))]
            for flip in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)):
                pool.append(self.moved(source, source_id, object_id, flip))
        pool = Grasp.cat(pool)
        if by == "evaluator":
            scores = self.evaluator().score(self.cloud(object_id), pool)
            return pool[torch.argsort(scores, descending=True)[:self.n].tolist()]
        scores = energy_scores(pool, self.cloud(object_id), self.model.hand,
                               generator=self.generator(object_id, "retrieval_ranked"))
        return pool[torch.argsort(scores, descending=True)[:self.n].tolist()]


def judge_row(grasps: Grasp, object_id: str, preset: str, workers: int, also: tuple[str, ...] = ()) -> dict:
    """Success, clean success and mean penetration under ``preset``; success under each of ``also``
    too (``success_<preset>``)."""
    def run(name):
        return judge_grasps(grasps, object_id, name, backend="process" if workers > 1 else "serial", workers=workers)

    results = run(preset)
    pen = np.array([1e3 * r.penetration for r in results])
    ok = np.array([r.success for r in results])
    cell = {"success": int(ok.sum()), "clean": int((ok & (pen <= CLEAN_MM)).sum()), "n": len(results),
            "penetration_mm": float(pen.mean())}
    for name in also:
        cell[f"success_{name}"] = int(sum(r.success for r in run(name)))
    return cell


def also_presets(args) -> tuple[str, ...]:
    """The further presets a table reports beside ``--preset`` (``--also-judge``; 'none': none)."""
    names = [] if args.also_judge == "none" else args.also_judge.split(",")
    return tuple(n for n in names if n and n != args.preset)


def ladder(args) -> None:
    import dataclasses

    from equigrasp.methods.geodexgrasp import GeoDexGrasp
    from equigrasp.methods.refine import REFINE_CONFIG, refine

    torch.set_num_threads(args.threads)
    data = Path(args.data)
    model = GeoDexGrasp.from_pretrained(args.model)
    bench = Ladder(model, data, args.n, args.seed)
    rows = args.rows.split(",")
    unknown = sorted(set(rows) - set(ROWS))
    if unknown:
        sys.exit(f"unknown rows {unknown}; rows: {', '.join(ROWS)}")
    objects = pick_objects(data, args.objects)
    out = {"model": args.model, "data": args.data, "n": args.n, "preset": args.preset, "refine": args.refine,
           "also": list(also_presets(args)), "objects": objects, "cells": {}}
    for split, ids in objects.items():
        for row in rows:
            variants = [row] + ([f"{row}+refine"] if args.refine else [])
            for object_id in ids:
                start = time.perf_counter()
                grasps = bench.grasps(row, object_id)
                cells = {row: judge_row(grasps, object_id, args.preset, args.workers, also_presets(args))}
                if args.refine:
                    refined = refine(grasps, bench.cloud(object_id), model.hand,
                                     dataclasses.replace(REFINE_CONFIG, iterations=args.refine),
                                     generator=bench.generator(object_id, row + "refine"))
                    cells[f"{row}+refine"] = judge_row(refined, object_id, args.preset, args.workers,
                                                       also_presets(args))
                for name in variants:
                    out["cells"].setdefault(split, {}).setdefault(name, {})[object_id] = cells[name]
                print(f"{split} {row:16s} {object_id:40s} " + "  ".join(
                    f"{k}: {v['success']}/{v['n']}" for k, v in cells.items())
                      + f"  ({time.perf_counter() - start:.1f} s)", file=sys.stderr, flush=True)
    if args.out:
        with atomic_write(args.out, "w") as f:
            json.dump(out, f, indent=1)
    print(table(out))


def table(out: dict) -> str:
    splits = list(out["cells"])
    names = list(next(iter(out["cells"].values())))
    also = out.get("also", [])
    head = "| what feeds the judge | " + " | ".join(
        f"{s}: success / clean / pen. mm" + "".join(f" / {a}" for a in also) for s in splits) + " |"
    lines = [head, "|---|" + "---|" * len(splits)]
    for name in names:
        cells = []
        for split in splits:
            per = out["cells"][split].get(name, {})
            n = sum(v["n"] for v in per.values()) or 1
            ok, clean = sum(v["success"] for v in per.values()), sum(v["clean"] for v in per.values())
            pen = np.mean([v["penetration_mm"] for v in per.values()]) if per else float("nan")
            extra = "".join(f" / {100 * sum(v[f'success_{a}'] for v in per.values()) / n:.1f} %" for a in also)
            cells.append(f"{100 * ok / n:.1f} % / {100 * clean / n:.1f} % / {pen:.1f}{extra}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    sizes = ", ".join(f"{s}: {len(out['objects'][s])} objects" for s in splits)
    return "\n".join(lines) + f"\n\n{out['n']} grasps an object ({sizes}), preset {out['preset']}"


# ------------------------------------------------------------------------------------ one-step denoising
@torch.no_grad()
def denoised(model, cloud: torch.Tensor, truth: Grasp, t: int, generator: torch.Generator) -> Grasp:
    """Stage 3's one-step estimate of ``truth`` (its own wrist rotations) from ``truth`` noised
    to step ``t`` (the forward process): how precisely the network places a grasp it has seen,
    apart from which grasp the sampler's chain settles on."""
    cfg = model.config
    n = len(truth)
    points = cloud[None, :, :3]
    features = model.features(points)
    R = truth.rotation.float()
    sub = torch.randperm(points.shape[1], generator=generator)[:cfg.denoiser_points]
    shape, scale = model.shape_condition(features)
    tokens = model.denoiser.encode_points(points[:, sub] - features.centroid[:, None, :])
    pose = model.pose_vector(R, truth.translation.float(), truth.joints.float(), features.centroid)
    h0 = model.normalizer.normalize(pose)
    steps = torch.full((n,), int(t), dtype=torch.long)
    h_t = cfg.schedule.add_noise(h0, torch.randn(h0.shape, generator=generator), steps)
    canon, normals = model.sample_clouds(points[:, sub], cloud[None, sub, 3:], features, R)
    out = model.denoiser(h_t, steps, tokens, model.stage3_frame(R, n), shape, scale,
                         model.local_context(h_t, R, canon, normals))
    x0 = cfg.schedule.to_eps_x0(cfg.prediction, out, h_t, steps)[1]
    R, t_hat, q = model.split_pose(model.normalizer.unnormalize(x0), R)
    q = torch.minimum(torch.maximum(q, model.joint_limits[:, 0]), model.joint_limits[:, 1])
    return Grasp(cfg.hand, R, model.object_translation(R, t_hat, features.centroid), q, truth.joint_names)


def reconstruct(args) -> None:
    """Judge stage 3's one-step reconstructions of the dataset's passing grasps at several noise
    levels; with the joint and wrist-position errors against the grasps themselves."""
    from equigrasp.methods.geodexgrasp import GeoDexGrasp

    torch.set_num_threads(args.threads)
    data = Path(args.data)
    model = GeoDexGrasp.from_pretrained(args.model)
    if model.config.stage3 != "vn":
        sys.exit("reconstruct reads the VN stage 3 only")
    bench = Ladder(model, data, args.n, args.seed)
    objects = pick_objects(data, args.objects)
    lines = ["| split | t (of T) | alpha_bar_t | success / clean / pen. mm | joint error deg | wrist error mm |",
             "|---|---|---|---|---|---|"]
    for split, ids in objects.items():
        for t in [int(x) for x in args.steps.split(",")]:
            ok = clean = total = 0
            pens, joint_err, wrist_err = [], [], []
            for object_id in ids:
                truth = cycled(bench.passing(object_id), args.n)
                guess = denoised(model, bench.cloud(object_id), truth, t, bench.generator(object_id, f"t{t}"))
                cell = judge_row(guess, object_id, args.preset, args.workers)
                ok, clean, total = ok + cell["success"], clean + cell["clean"], total + cell["n"]
                pens.append(cell["penetration_mm"])
                joint_err.append(float((guess.joints - truth.joints.float()).abs().mean()) * 180 / np.pi)
                wrist_err.append(1e3 * float((guess.translation - truth.translation.float()).norm(dim=1).mean()))
            abar = model.config.schedule.alpha_bar(t)
            lines.append(f"| {split} | {t} | {abar:.3g} | {100 * ok / total:.1f} % / {100 * clean / total:.1f} % / "
                         f"{np.mean(pens):.1f} | {np.mean(joint_err):.2f} | {np.mean(wrist_err):.2f} |")
            print(lines[-1], file=sys.stderr, flush=True)
    print("\n".join(lines))


# ------------------------------------------------------------------------------------ subsets
def subset(args) -> None:
    data, out = Path(args.data).resolve(), Path(args.out)
    ids = [i.strip() for i in args.objects.split(",") if i.strip()]
    index = load_index(data)["objects"]
    missing = [i for i in ids if i not in index]
    if missing:
        sys.exit(f"{data} has no shards for {missing}")
    (out / "shards").mkdir(parents=True, exist_ok=True)
    for object_id in ids:
        link = shard_path(out, object_id)
        if not link.exists():
            os.symlink(shard_path(data, object_id), link)
    with atomic_write(out / "splits.json", "w") as f:
        json.dump({"format": "equigrasp-splits", "version": 1,
                   "splits": {"train": sorted(ids), "val": sorted(ids), "test": []}}, f, indent=1)
    write_index(out, {"subset_of": str(data), "objects": ids})
    print(f"{out}: {len(ids)} objects of {data}, "
          f"{sum(index[i]['passed'] for i in ids)} passing grasps, train = val")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reconstruct", help="judge stage 3's one-step reconstructions of noised dataset grasps")
    r.add_argument("--model", required=True)
    r.add_argument("--data", required=True)
    r.add_argument("--objects", default="train:6")
    r.add_argument("--steps", default="0,10,30,50,70,90", help="noise steps t (comma-separated)")
    r.add_argument("--n", type=int, default=16)
    r.add_argument("--preset", default="default")
    r.add_argument("--workers", type=int, default=1)
    r.add_argument("--threads", type=int, default=1)
    r.add_argument("--seed", type=int, default=0)
    p = sub.add_parser("ladder", help="judge every rung of the ladder")
    p.add_argument("--model", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--objects", default="train:6,test:6", help="SPLIT:K items (default train:6,test:6)")
    p.add_argument("--rows", default=",".join(ROWS))
    p.add_argument("--n", type=int, default=32)
    p.add_argument("--refine", type=int, default=0, help="also judge each row after this many refinement steps")
    p.add_argument("--preset", default="default")
    p.add_argument("--also-judge", default="dexgraspbench",
                   help="further presets whose success the table reports beside --preset ('none')")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    s = sub.add_parser("subset", help="a dataset folder of a few objects (train = val) for memorisation")
    s.add_argument("--data", required=True)
    s.add_argument("--objects", required=True, help="comma-separated object ids")
    s.add_argument("--out", required=True)
    args = parser.parse_args()
    {"ladder": ladder, "reconstruct": reconstruct, "subset": subset}[args.command](args)


if __name__ == "__main__":
    main()

"""Training the shared grasp evaluator (:class:`~equigrasp.models.evaluator.GraspEvaluator`).

    train_evaluator(["datasets/shadow-v1", "datasets/shadow-v1-samples"], "runs/evaluator",
                    EvaluatorConfig(hand="shadow"), TrainConfig(steps=4000, batch_size=64))

Every labelled grasp of the ``train`` split of each dataset folder (``passed_only=False``: the
positives and the negatives a shard keeps) is one item, labelled by
:meth:`EvaluatorConfig.labels` (the judge's verdict, or with ``max_penetration`` the clean
verdict); the folders' items are pooled. At every
checkpoint the ``val`` split's grasps are scored (fixed clouds and subsamples): ``val/loss``
(binary cross-entropy, lower is better, selects the kept weights), ``val/accuracy``, ``val/auc``
(ROC AUC within objects: the probability that a passing grasp of an object outscores a failing
one of the same object, averaged over objects that have both; what ranking needs), and for each
folder ``val/<k>/...`` the same on that folder alone. The run resumes from ``out`` like every
:func:`~equigrasp.methods.training.fit` run; the selected model is written to ``out/model``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from equigrasp.errors import InvalidInputError, require
from equigrasp.methods.training import TrainConfig, fit, load_best
from equigrasp.models.evaluator import EvaluatorConfig, GraspEvaluator

VAL_ITEMS = 2048  # per folder


def auc_within(scores: np.ndarray, labels: np.ndarray, groups: Sequence[str]) -> float:
    """Mean over groups with both classes of P(score of a positive > score of a negative) (ties half)."""
    groups = np.asarray(groups)
    values = []
    for g in np.unique(groups):
        s, y = scores[groups == g], labels[groups == g].astype(bool)
        pos, neg = s[y], s[~y]
        if len(pos) and len(neg):
            values.append(float((pos[:, None] > neg[None]).mean() + 0.5 * (pos[:, None] == neg[None]).mean()))
    return float(np.mean(values)) if values else float("nan")


def train_evaluator(data: Sequence[str | os.PathLike], out: str | os.PathLike, config: EvaluatorConfig,
                    train: TrainConfig, *, val_split: str | None = "val", num_points: int = 1024,
                    log: Callable[[str], None] | None = print) -> GraspEvaluator:
    """Train an evaluator on the labelled grasps of ``data``'s train splits; returns the selected model.

    Args:
        data: dataset folders of ``config.hand`` (synthesised shards, judged samples, ...).
        out: run folder (checkpoints, log, ``best``, ``model``); rerun to resume.
        val_split: split scored at every checkpoint (None or missing everywhere: keep the last step).
        num_points: cloud points each item carries (the model subsamples ``config.num_points``).
    """
    from equigrasp.data.dataset import GraspDataset, collate_grasps, load_splits

    data = [Path(d) for d in data]
    require(len(data) >= 1, "train_evaluator needs at least one dataset folder")
    parts = [GraspDataset(d, "train", num_points=num_points, passed_only=False, label=config.labels) for d in data]
    for d, part in zip(data, parts):
        require(part.hand == config.hand, f"{d} holds {part.hand} grasps, but the evaluator is for {config.hand}")
        if bool(part._success.all()) or not bool(part._success.any()):
            raise InvalidInputError(f"the train split of {d} has only {'passing' if part._success.all() else 'failing'} "
                                    "grasps; an evaluator needs both (build it with --keep-failed > 0)")
    dataset = torch.utils.data.ConcatDataset(parts)
    model = GraspEvaluator(config)
    if log is not None:
        counts = ", ".join(f"{d}: {len(p):,} grasps ({int(p._success.sum()):,} passing) on {len(p.object_ids)} objects"
                           for d, p in zip(data, parts))
        log(f"evaluator: {counts}")
    val = None
    if val_split is not None:
        val = [_val_items(d, val_split, num_points, config) for d in data if val_split in load_splits(d)]
        val = [v for v in val if v is not None] or None
    validate = None if val is None else _validator(model, val, collate_grasps)
    fit(model, dataset, train, out, collate_fn=collate_grasps, log=log, validate=validate,
        select=None if validate is None else "loss")
    best = load_best(out, model) if validate is not None else None
    if best is not None and log is not None:
        log(f"evaluator: kept step {best['step']} (validation loss {best['value']:.4g})")
    model.eval()
    if int(os.environ.get("RANK", "0")) == 0:
        model.save_pretrained(Path(out) / "model")
    return model


def _val_items(data: Path, split: str, num_points: int, config: EvaluatorConfig) -> list[dict] | None:
    from equigrasp.data.dataset import GraspDataset

    try:
        dataset = GraspDataset(data, split, num_points=num_points, passed_only=False, label=config.labels)
    except InvalidInputError:
        return None
    count = min(VAL_ITEMS, len(dataset))
    return [dataset[i] for i in torch.linspace(0, len(dataset) - 1, count).round().long().tolist()]


def _validator(model: GraspEvaluator, folders: list[list[dict]], collate) -> Callable[[], dict[str, float]]:
    def validate() -> dict[str, float]:
        terms: dict[str, float] = {}
        pooled = {"loss": [], "scores": [], "labels": [], "groups": []}
        for k, items in enumerate(folders):
            losses, scores, labels, groups = [], [], [], []
            for start in range(0, len(items), 256):
                batch = collate(items[start:start + 256])
                generator = torch.Generator().manual_seed(start)
                points, normals = model.subsample(batch["points"], batch["normals"], generator)
                logits = model.logits(points, normals, batch["grasp"])
                y = batch["success"].float()
                losses.append(torch.nn.functional.binary_cross_entropy_with_logits(logits, y, reduction="none"))
                scores.append(logits)
                labels.append(y)
                groups += batch["object_id"]
            loss, s, y = torch.cat(losses), torch.cat(scores).numpy(), torch.cat(labels).numpy()
            terms |= {f"{k}/loss": float(loss.mean()), f"{k}/accuracy": float(((s > 0) == (y > 0.5)).mean()),
                      f"{k}/auc": auc_within(s, y, groups)}
            for name, value in (("loss", loss.numpy()), ("scores", s), ("labels", y), ("groups", groups)):
                pooled[name].append(np.asarray(value))
        s, y = np.concatenate(pooled["scores"]), np.concatenate(pooled["labels"])
        terms |= {"loss": float(np.concatenate(pooled["loss"]).mean()), "accuracy": float(((s > 0) == (y > 0.5)).mean()),
                  "auc": auc_within(s, y, np.concatenate(pooled["groups"]))}
        return terms
    return validate

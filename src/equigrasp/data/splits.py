"""Splits over base objects for datasets that hold objects at several scales, and nested subsets.

A scaled instance ``"<base>@<scale>"`` (:func:`equigrasp.objects.split_scale`) is a new grasp
problem but not a new shape: a model trained on ``shapes/000@0.80`` has seen ``shapes/000``. So
:func:`grouped_splits` splits *base objects* and every instance of a base goes with it. A build
may pin base objects to the split they have in an earlier dataset (``equigrasp synth
--splits-from DIR``): old and new models are then tested on the same objects, and neither was
trained on the other's test objects.

:func:`nested_subsets` orders the training base objects (pinned training objects first, then
the others in a seeded permutation) and cuts the order at a few sizes: each subset holds every
instance of its first k base objects, so the subsets are nested, as a scaling curve (success
against the number of training objects) needs.

Files written beside the shards::

    DIR/splits.json    train / val / test instance ids (:func:`equigrasp.data.dataset.save_splits`)
    DIR/subsets.json   {"format": "equigrasp-subsets", "version": 1, "split": "train",
                        "unit": "base objects", "seed": 0, "pinned_from": DIR or null,
                        "order": [base ids], "subsets": {"train_38": [instance ids], ...}}

:func:`build_order` gives the order in which ``equigrasp synth`` makes the objects of such a
folder: test, then val, then train in subset order, so a build stopped early already holds a
test set and the smallest subsets.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from equigrasp._io import atomic_write, read_document
from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.objects.sets import split_scale

SUBSETS_FORMAT = "equigrasp-subsets"
SUBSETS_VERSION = 1
SUBSET_SIZES = (150, 500)  # base objects; the pinned training objects and all of train are added
_SPLITS = ("train", "val", "test")


def group_by_base(object_ids: Iterable[str]) -> dict[str, list[str]]:
    """Base id -> its instance ids (sorted), for de-duplicated ids; bases sorted."""
    groups: dict[str, list[str]] = {}
    for object_id in sorted(set(object_ids)):
        groups.setdefault(split_scale(object_id)[0], []).append(object_id)
    return dict(sorted(groups.items()))


def grouped_splits(object_ids: Iterable[str], *, seed: int = 0, pinned: Mapping[str, str] | None = None,
                   test_fraction: float = 0.05, val_fraction: float = 0.05, min_test: int = 100,
                   min_val: int = 100) -> dict[str, list[str]]:
    """Object-level ``train`` / ``val`` / ``test`` in which all scales of a base object share a split.

    Args:
        object_ids: instance ids (base ids and ``<base>@<scale>`` ids).
        seed: permutes the free base objects (``numpy.random.default_rng(seed)`` over their sorted ids).
        pinned: base id (or an instance id, read as its base) -> split name; these bases go
            there with all their instances. Entries whose base is not among ``object_ids`` are
            ignored (see :func:`pinned_splits`).
        test_fraction, val_fraction, min_test, min_val: test receives free base objects, in
            permutation order, until it holds at least ``max(min_test, ceil(test_fraction * n))``
            instances (n: all instances), val then until ``max(min_val, ceil(val_fraction * n))``;
            neither target exceeds n // 4, so a small build keeps most of its objects for training.
            Pinned instances count toward the targets; the rest is train.

    Returns:
        split name -> sorted instance ids; deterministic in the set of ids, ``seed`` and ``pinned``.
    """
    require(0 <= test_fraction < 1 and 0 <= val_fraction < 1 and test_fraction + val_fraction < 1,
            f"need 0 <= test_fraction, val_fraction with a sum below 1, got {test_fraction}, {val_fraction}")
    require_int(seed, "seed", 0)
    groups = group_by_base(object_ids)
    fixed: dict[str, str] = {}
    for object_id, split in (pinned or {}).items():
        base = split_scale(object_id)[0]
        require(split in _SPLITS, f"pinned split {split!r} of {object_id!r} is not one of {', '.join(_SPLITS)}")
        require(fixed.setdefault(base, split) == split,
                f"base object {base!r} is pinned to both {fixed[base]!r} and {split!r}")
    n = sum(len(ids) for ids in groups.values())
    targets = {"test": min(max(min_test, math.ceil(test_fraction * n)), n // 4),
               "val": min(max(min_val, math.ceil(val_fraction * n)), n // 4)}
    out: dict[str, list[str]] = {name: [] for name in _SPLITS}
    for base, split in fixed.items():
        out[split] += groups.get(base, [])
    free = [base for base in groups if base not in fixed]
    for i in np.random.default_rng(seed).permutation(len(free)):
        name = next((s for s in ("test", "val") if len(out[s]) < targets[s]), "train")
        out[name] += groups[free[i]]
    return {name: sorted(ids) for name, ids in out.items()}


def pinned_splits(splits: Mapping[str, Sequence[str]]) -> dict[str, str]:
    """Base id -> split name, from an earlier dataset's splits (``load_splits(DIR)``)."""
    return {split_scale(object_id)[0]: name for name, ids in splits.items() for object_id in ids}


def nested_subsets(train_ids: Iterable[str], *, seed: int = 0, first: Iterable[str] = (),
                   sizes: Sequence[int] = SUBSET_SIZES) -> tuple[list[str], dict[str, list[str]]]:
    """Nested training subsets for a scaling curve, counted in base objects.

    Args:
        train_ids: the training instance ids.
        seed: permutes the training bases not in ``first``.
        first: ids whose bases come first in the order (e.g. an earlier dataset's train split);
            those not among ``train_ids`` are ignored.
        sizes: subset sizes (base objects) between ``first`` and all of train.

    Returns:
        ``order``: the training base ids (those of ``first`` sorted, then the others permuted);
        ``subsets``: ``"train_<k>"`` -> the sorted instance ids of the first k bases of the order,
        for k = the number of ``first`` bases in train, each size of ``sizes`` between it and the
        number of training bases, and that number (all of train). Each subset contains the smaller ones.
    """
    groups = group_by_base(train_ids)
    head = sorted({split_scale(i)[0] for i in first} & set(groups))
    rest = [base for base in groups if base not in set(head)]
    order = head + [rest[i] for i in np.random.default_rng(seed).permutation(len(rest))]
    cuts = sorted({len(head), len(order)} - {0} | {k for k in sizes if len(head) < k < len(order)})
    return order, {f"train_{k}": sorted(i for base in order[:k] for i in groups[base]) for k in cuts}


def save_subsets(root: str | os.PathLike, order: Sequence[str], subsets: Mapping[str, Sequence[str]], *,
                 seed: int, pinned_from: str | None = None) -> Path:
    """Write ``root/subsets.json`` atomically (see the module docstring)."""
    doc = {"format": SUBSETS_FORMAT, "version": SUBSETS_VERSION, "split": "train", "unit": "base objects",
           "seed": int(seed), "pinned_from": pinned_from, "order": list(order),
           "subsets": {name: list(ids) for name, ids in subsets.items()}}
    path = Path(root) / "subsets.json"
    with atomic_write(path, "w") as f:
        json.dump(doc, f, indent=1)
    return path


def load_subsets(root: str | os.PathLike) -> dict[str, list[str]]:
    """``root/subsets.json``'s subsets: name (``train_<k>``) -> instance ids."""
    return {str(name): [str(i) for i in ids] for name, ids in _read_subsets(root)["subsets"].items()}


def load_subset_order(root: str | os.PathLike) -> list[str]:
    """``root/subsets.json``'s order of the training base objects."""
    return [str(i) for i in _read_subsets(root).get("order", [])]


def _read_subsets(root: str | os.PathLike) -> dict:
    path = Path(root) / "subsets.json"
    doc = read_document(path, SUBSETS_FORMAT, SUBSETS_VERSION, kind="subsets file",
                        missing="this dataset has no nested training subsets "
                                "(`equigrasp synth --scales ...` or `--splits-from DIR` writes them)")
    require(isinstance(doc.get("subsets"), dict), f"{path} is not an equigrasp subsets file (format {SUBSETS_FORMAT!r})")
    return doc


def build_order(splits: Mapping[str, Sequence[str]], order: Sequence[str]) -> list[str]:
    """Instance ids in the order a build makes them: test, val, then train by base ``order`` (the
    instances of one base together); ids of other splits, or of train bases not in ``order``, last."""
    groups = group_by_base(i for ids in splits.values() for i in ids)
    train = set(splits.get("train", ()))
    head = [*sorted(splits.get("test", ())), *sorted(splits.get("val", ())),
            *(i for base in order for i in groups.get(base, ()) if i in train)]
    seen = set(head)
    return head + sorted(i for ids in groups.values() for i in ids if i not in seen)

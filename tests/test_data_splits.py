"""Splits over base objects (all scales of an object share a split), pinned splits, nested subsets."""

from __future__ import annotations

import pytest

from equigrasp.data.splits import (
    build_order,
    group_by_base,
    grouped_splits,
    load_subset_order,
    load_subsets,
    nested_subsets,
    pinned_splits,
    save_subsets,
)
from equigrasp.errors import InvalidInputError

BASES = [f"shapes/{i:03d}" for i in range(60)]
IDS = BASES + [f"{b}@0.80" for b in BASES] + [f"{b}@1.25" for b in BASES[::2]]  # 150 instances


def _base(object_id):
    return object_id.partition("@")[0]


def test_every_scale_of_a_base_object_shares_its_split_and_pinned_ones_stay():
    pinned = {"shapes/001": "test", "shapes/002": "train", "shapes/003@0.80": "val"}
    splits = grouped_splits(IDS, seed=3, pinned=pinned, min_test=20, min_val=10)
    owner = {i: name for name, ids in splits.items() for i in ids}
    assert sorted(owner) == sorted(IDS)  # every instance in exactly one split
    for base, ids in group_by_base(IDS).items():
        assert len({owner[i] for i in ids}) == 1, base
    assert owner["shapes/001@0.80"] == "test" and owner["shapes/002@0.80"] == "train" and owner["shapes/003"] == "val"
    assert 20 <= len(splits["test"]) < 23 and 10 <= len(splits["val"]) < 13  # whole bases of 2-3 instances
    assert splits == grouped_splits(list(reversed(IDS)), seed=3, pinned=pinned, min_test=20, min_val=10)
    assert splits != grouped_splits(IDS, seed=4, pinned=pinned, min_test=20, min_val=10)


def test_split_sizes_use_the_larger_of_the_fraction_and_the_minimum_but_leave_train_most():
    big = grouped_splits(IDS, test_fraction=0.2, val_fraction=0.0, min_test=10, min_val=0)
    assert 30 <= len(big["test"]) <= 32 and big["val"] == []
    small = grouped_splits(IDS[:12], min_test=100, min_val=100)  # 12 instances: targets capped at 12 // 4
    assert 3 <= len(small["test"]) <= 4 and 3 <= len(small["val"]) <= 4 and len(small["train"]) >= 4
    with pytest.raises(InvalidInputError, match="pinned to both"):
        grouped_splits(IDS, pinned={"shapes/001": "test", "shapes/001@0.80": "train"})
    with pytest.raises(InvalidInputError, match="not one of"):
        grouped_splits(IDS, pinned={"shapes/001": "holdout"})


def test_nested_subsets_start_with_the_given_objects_and_contain_each_other(tmp_path):
    splits = grouped_splits(IDS, pinned={"shapes/001": "test"}, min_test=10, min_val=10)
    train_bases = sorted({_base(i) for i in splits["train"]})
    first = [f"{train_bases[7]}@0.80", train_bases[3], "shapes/001", "shapes/777"]  # test and unbuilt: ignored
    order, subsets = nested_subsets(splits["train"], seed=0, first=first, sizes=(10, 25, 1000))
    head = sorted([train_bases[3], train_bases[7]])
    assert order[:2] == head and sorted(order) == train_bases
    n = len(order)
    assert list(subsets) == [f"train_{k}" for k in (2, 10, 25, n)]
    names = list(subsets)
    for small, large in zip(names, names[1:]):
        assert set(subsets[small]) < set(subsets[large])
    assert set(subsets[f"train_{n}"]) == set(splits["train"])
    assert {_base(i) for i in subsets["train_10"]} == set(order[:10])  # every scale of its bases
    assert pinned_splits({"test": ["shapes/001@0.80"], "train": ["shapes/002"]}) == {
        "shapes/001": "test", "shapes/002": "train"}
    save_subsets(tmp_path, order, subsets, seed=0, pinned_from="datasets/shadow-v1")
    assert load_subsets(tmp_path) == subsets and load_subset_order(tmp_path) == order
    with pytest.raises(InvalidInputError, match="no nested training subsets"):
        load_subsets(tmp_path / "missing")


def test_the_build_order_is_test_then_val_then_train_by_subset():
    splits = grouped_splits(IDS, min_test=10, min_val=10)
    order, _ = nested_subsets(splits["train"], seed=1)
    built = build_order(splits, order)
    assert sorted(built) == sorted(IDS)
    t, v = len(splits["test"]), len(splits["val"])
    assert set(built[:t]) == set(splits["test"]) and set(built[t:t + v]) == set(splits["val"])
    train_bases = list(dict.fromkeys(_base(i) for i in built[t + v:]))
    assert train_bases == order  # the instances of a base come together, in subset order

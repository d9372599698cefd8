"""Dataset cards: figures measured from the shards, the rebuild command, the CLI."""

from __future__ import annotations

import math

import numpy as np
from test_data_shards import make_shard

from equigrasp.cli import main
from equigrasp.data.card import dataset_card, dataset_stats
from equigrasp.data.dataset import make_splits, save_splits
from equigrasp.data.shards import shard_path, write_index, write_shard


def build(root):
    ids = ["primitives/sphere_r040", "household/mug"]
    for i, name in enumerate(ids):
        write_shard(shard_path(root, name), make_shard(name, b=6, seed=i))
    write_index(root, {"hand": "shadow", "judge": "default", "command": "equigrasp synth --hand shadow ..."})
    save_splits(root, make_splits(ids, val_fraction=0.0, test_fraction=0.5))
    return ids


def test_stats_count_what_the_shards_hold(tmp_path):
    build(tmp_path)
    s = dataset_stats(tmp_path)
    assert s["candidates"] == 12 and s["passed"] == 6 and math.isclose(s["pass_rate"], 0.5)
    # make_shard: penetration linspace(0, 4 mm, 6), passing rows 0, 2, 4 -> 0, 1.6, 3.2 mm
    np.testing.assert_allclose(s["penetration_mm"], 1.6, atol=1e-4)
    row = s["objects"][0]
    np.testing.assert_allclose(row["penetration_max_mm"], 3.2, atol=1e-4)
    assert row["joint_std_rad"] > 0 and 0 < row["rotation_diversity_deg"] < 180
    assert s["split_counts"] == {"train": 1, "val": 0, "test": 1}
    assert math.isclose(s["core_seconds"], 3.0)


def test_card_names_the_rebuild_command_and_every_object(tmp_path, capsys):
    ids = build(tmp_path)
    card = dataset_card(tmp_path, "tiny")
    assert card.startswith("# tiny") and "equigrasp synth --hand shadow ..." in card
    assert all(f"`{i}`" in card for i in ids) and "pass rate of raw candidates 50.0 %" in card
    out = tmp_path / "card.md"
    assert main(["card", str(tmp_path), "--name", "tiny", "--out", str(out)]) == 0
    assert out.read_text() == card
    assert main(["card", str(tmp_path / "missing")]) == 2
    assert "not an equigrasp dataset folder" in capsys.readouterr().err


def test_objects_without_candidates_are_recorded_and_listed(tmp_path):
    from equigrasp.data.shards import read_shard
    from equigrasp.data.synthesis.runner import empty_shard

    build(tmp_path)
    path = write_shard(shard_path(tmp_path, "primitives/box_x200_y050_z020"),
                       empty_shard("shadow", "primitives/box_x200_y050_z020", "wider than the gripper everywhere"))
    assert len(read_shard(path).grasp) == 0
    write_index(tmp_path)
    card = dataset_card(tmp_path, "tiny")
    assert "Objects without candidates (1)" in card and "wider than the gripper everywhere" in card
    assert dataset_stats(tmp_path)["candidates"] == 12


def test_a_thinned_dataset_counts_every_candidate_and_says_what_it_kept(tmp_path):
    from equigrasp.data.shards import read_shard, thin_failed

    build(tmp_path)
    path = shard_path(tmp_path, "household/mug")
    write_shard(path, thin_failed(read_shard(path), 1))  # 3 passing + 1 of the 3 failing kept
    s = dataset_stats(tmp_path)
    assert s["candidates"] == 12 and s["passed"] == 6 and s["kept"] == 10 and s["keep_failed"] == [1]
    assert s["objects"][0]["reasons"] == {"passed": 3, "push": 3}
    card = dataset_card(tmp_path, "tiny")
    assert "pass rate of raw candidates 50.0 %" in card and "The shards keep 10 of them" in card
    assert "the first 1 of each object" in card and "Every candidate is kept" not in card


def test_the_card_gives_the_share_of_passing_grasps_with_positive_q1(tmp_path):
    from equigrasp.data.shards import Shard

    build(tmp_path)
    assert dataset_stats(tmp_path)["q1_positive"] is None  # these shards carry no q1
    shard = make_shard("household/mug", b=6, seed=1)  # rows 0, 2, 4 pass
    q1 = np.array([0.1, 0.5, 0.0, 0.5, 0.2, 0.0])  # positive for 2 of the 3 passing rows
    write_shard(shard_path(tmp_path, "household/mug"),
                Shard(shard.grasp, shard.success, shard.reason, shard.metrics | {"q1": q1}, shard.attrs))
    assert math.isclose(dataset_stats(tmp_path)["q1_positive"], 2 / 3)
    assert "Q1 > 0 for 67 % of them" in dataset_card(tmp_path, "tiny")


def test_the_card_gives_the_pass_rate_of_each_judge_and_the_subsets(tmp_path):
    from equigrasp.data.shards import Shard, read_shard, thin_failed
    from equigrasp.data.splits import save_subsets

    build(tmp_path)
    for object_id, verdict in (("household/mug", [1, 1, 0, 0, 0, 1]), ("primitives/sphere_r040", [1, 0, 0, 0, 0, 0])):
        shard = read_shard(shard_path(tmp_path, object_id))  # rows 0, 2, 4 pass the main judge
        shard = Shard(shard.grasp, shard.success, shard.reason,
                      shard.metrics | {"judge_dexgraspbench": np.array(verdict, np.float32)}, shard.attrs)
        write_shard(shard_path(tmp_path, object_id), thin_failed(shard, 0))  # counts survive the thinning
    write_index(tmp_path, {"hand": "shadow", "judge": "default", "command": "synth",
                           "out_of_range": {"range_m": {"min_longest": 0.04, "max_longest": 0.25, "max_shortest": 0.12},
                                            "count": 2, "reasons": {"longest extent < 40 mm": 2}}})
    save_subsets(tmp_path, ["household/mug"], {"train_1": ["household/mug", "household/mug@0.80"]}, seed=0)
    s = dataset_stats(tmp_path)
    assert s["judges"]["dexgraspbench"]["passed"] == 4 and math.isclose(s["judges"]["dexgraspbench"]["pass_rate"], 4 / 12)
    assert math.isclose(s["judges"]["dexgraspbench"]["of_passed"], 2 / 6)  # rows 0 of both objects
    card = dataset_card(tmp_path, "tiny")
    assert "pass rate of raw candidates 50.0 %" in card
    assert "The `dexgraspbench` shake test (metric `judge_dexgraspbench`) passes 33.3 % of all candidates (4); " \
           "33.3 % of the grasps that passed the `default` test pass it too." in card
    assert "| passed dexgraspbench |" in card and "`train_1` 1 objects (2 instances)" in card
    assert "2 objects, 2 with longest extent < 40 mm" in card

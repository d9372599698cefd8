"""`equigrasp relabel`: a further preset's verdict on every stored candidate, exact against the
judge, resumable, stale-aware, writing nothing but the dataset; preset identity records."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from test_data_shards import make_shard

from equigrasp.cli import main
from equigrasp.data.card import dataset_card, dataset_stats
from equigrasp.data.labels import RelabelFailed, relabel_dataset, relabel_shard, stale_reasons
from equigrasp.data.shards import Shard, load_index, read_shard, shard_path, thin_failed, write_index, write_shard
from equigrasp.errors import InvalidInputError
from equigrasp.sim import judge_grasps, preset_record, stale_fields

# Rows of shadow-v1's committed shards on which the two presets disagree (found by judging their
# first 60 rows with both): sphere row 8 fails `default` but passes `dexgraspbench`; box row 26
# passes `default` but fails `dexgraspbench`; rows 0 pass both, sphere row 1 fails both.
SPHERE, BOX = "primitives/sphere_r040", "primitives/box_x060_y060_z060"
ROWS = {SPHERE: [0, 8, 1], BOX: [0, 26]}
SOURCE = "datasets/shadow-v1"


def tiny_dataset(root, rows=ROWS) -> dict[str, Shard]:
    """A dataset folder of a few real shadow-v1 grasps per object, labelled by `default` as there
    (no dexgraspbench verdicts); returns the shards written."""
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / SOURCE
    shards = {}
    for object_id, picked in rows.items():
        whole = read_shard(shard_path(src, object_id))
        shard = Shard(whole.grasp[picked], whole.success[picked], tuple(whole.reason[i] for i in picked),
                      {k: v[picked] for k, v in whole.metrics.items() if not k.endswith("_dexgraspbench")},
                      {"judge": "default", "seconds": 1.0})
        write_shard(shard_path(root, object_id), shard)
        shards[object_id] = shard
    write_index(root, {"hand": "shadow", "judge": "default", "command": "equigrasp synth --hand shadow ..."})
    return shards


def verdict(root, object_id, preset="dexgraspbench") -> np.ndarray:
    return read_shard(shard_path(root, object_id)).metrics[f"judge_{preset}"]


def test_preset_records_find_changed_presets():
    record = preset_record("dexgraspbench")
    assert record["name"] == "dexgraspbench" and len(record["sha"]) == 12
    assert record == json.loads(json.dumps(record)) and stale_fields(record, "dexgraspbench") == ()
    assert preset_record("default")["sha"] != record["sha"]
    assert stale_fields(None, "dexgraspbench") == ("unrecorded",)
    older = json.loads(json.dumps(record))
    older["config"]["push_time"] = 1.0
    del older["config"]["tracked_point"]  # a field added since: counts as its default ("com"), not dexgraspbench's
    assert stale_fields(older, "dexgraspbench") == ("push_time", "tracked_point")
    newer_default = preset_record("default")
    del newer_default["config"]["tracked_point"]  # the default preset keeps the new field's default: current
    assert stale_fields(newer_default, "default") == ()
    assert stale_fields(record | {"protocol": 0}, "dexgraspbench") == ("protocol",)


def test_relabel_adds_the_judges_verdicts_and_a_rerun_is_a_no_op(tmp_path):
    shards = tiny_dataset(tmp_path)
    done = relabel_dataset(tmp_path, "dexgraspbench", workers=1, stream=io.StringIO())
    assert done["relabelled"] == 2 and done["grasps"] == 5 and not done["failed"]
    for object_id, shard in shards.items():
        back = read_shard(shard_path(tmp_path, object_id))
        expected = judge_grasps(shard.grasp, object_id, "dexgraspbench", backend="serial")
        np.testing.assert_array_equal(back.metrics["judge_dexgraspbench"], [r.success for r in expected])
        np.testing.assert_allclose(back.metrics["sim_penetration_dexgraspbench"], [r.penetration for r in expected],
                                   rtol=1e-6)
        np.testing.assert_array_equal(back.success, shard.success)  # labels/success untouched
        assert back.attrs["judge_presets"]["dexgraspbench"] == preset_record("dexgraspbench")
        assert back.attrs["also_judge"] == ["dexgraspbench"] and stale_reasons(back, "dexgraspbench") == ()
    # the two presets disagree on these rows, so a copy of labels/success would fail here
    np.testing.assert_array_equal(verdict(tmp_path, SPHERE), [1, 1, 0])
    np.testing.assert_array_equal(verdict(tmp_path, BOX), [1, 0])
    index = load_index(tmp_path)
    assert index["objects"][SPHERE]["judge_passed"] == {"dexgraspbench": 2}
    assert index["info"]["also_judge"] == ["dexgraspbench"]
    assert index["info"]["relabelled"] == {"dexgraspbench": preset_record("dexgraspbench")["sha"]}
    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "shards").iterdir()}
    log = io.StringIO()
    again = relabel_dataset(tmp_path, "dexgraspbench", workers=1, stream=log)
    assert again["relabelled"] == 0 and again["current"] == 2 and "2 current, 0 to judge" in log.getvalue()
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "shards").iterdir()} == mtimes
    s = dataset_stats(tmp_path)  # 5 candidates: 3 pass default, 3 pass dexgraspbench
    assert math.isclose(s["pass_rate"], 3 / 5) and math.isclose(s["judges"]["dexgraspbench"]["pass_rate"], 3 / 5)
    assert "passes 60.0 % of all candidates (3)" in dataset_card(tmp_path, "tiny")


def test_a_partial_run_resumes_and_stale_labels_are_replaced(tmp_path, monkeypatch):
    import equigrasp.data.labels as labels

    tiny_dataset(tmp_path, {SPHERE: [8], BOX: [26]})
    real = labels.judge_metrics

    def dies_on_the_box(grasp, obj, presets, *, hand):
        if obj == BOX:
            raise RuntimeError("killed")
        return real(grasp, obj, presets, hand=hand)

    monkeypatch.setattr(labels, "judge_metrics", dies_on_the_box)
    (tmp_path / "shards" / ".primitives_box.h5.abc.tmp").write_bytes(b"a killed writer's")
    with pytest.raises(RelabelFailed, match="1 of 2 shards failed"):
        relabel_dataset(tmp_path, "dexgraspbench", workers=1, stream=io.StringIO())
    assert not list((tmp_path / "shards").glob(".*.tmp"))
    assert "judge_dexgraspbench" not in read_shard(shard_path(tmp_path, BOX)).metrics
    assert BOX in load_index(tmp_path)["info"]["relabel_failed"]
    sphere_mtime = shard_path(tmp_path, SPHERE).stat().st_mtime_ns
    monkeypatch.setattr(labels, "judge_metrics", real)
    log = io.StringIO()
    done = relabel_dataset(tmp_path, "dexgraspbench", workers=1, stream=log)
    assert done["relabelled"] == 1 and "1 current, 1 to judge" in log.getvalue()  # the finished shard is kept
    assert shard_path(tmp_path, SPHERE).stat().st_mtime_ns == sphere_mtime
    np.testing.assert_array_equal(verdict(tmp_path, BOX), [0])
    assert "relabel_failed" not in load_index(tmp_path)["info"]

    # a verdict made by an earlier version of the preset (here: a wrong one) is found and replaced
    shard = read_shard(shard_path(tmp_path, SPHERE))
    older = json.loads(json.dumps(preset_record("dexgraspbench")))
    older["config"]["push_time"] = 1.0
    write_shard(shard_path(tmp_path, SPHERE), Shard(
        shard.grasp, shard.success, shard.reason, shard.metrics | {"judge_dexgraspbench": np.zeros(1, np.float32)},
        shard.attrs | {"judge_presets": {"dexgraspbench": older}}))
    assert stale_reasons(read_shard(shard_path(tmp_path, SPHERE)), "dexgraspbench") == ("push_time",)
    assert "were made by another version of the preset" in dataset_card(tmp_path, "tiny")
    assert relabel_dataset(tmp_path, "dexgraspbench", workers=1, stream=io.StringIO())["relabelled"] == 1
    np.testing.assert_array_equal(verdict(tmp_path, SPHERE), [1])
    assert "another version" not in dataset_card(tmp_path, "tiny")


def test_a_thinned_shard_gets_an_estimated_count_over_every_candidate(monkeypatch):
    import equigrasp.data.labels as labels

    shard = make_shard(SPHERE, b=6)  # rows 0, 2, 4 pass the main judge
    thinned = thin_failed(Shard(shard.grasp, shard.success, shard.reason, shard.metrics,
                                shard.attrs | {"judge": "default"}), 1)  # keeps rows 0, 1, 2, 4 of 6
    new = np.array([1, 1, 0, 0], np.float32)  # the new preset on the kept rows: row 1 is the failing sample

    def fake(grasp, obj, presets, *, hand):
        return {"judge_dexgraspbench": new, "sim_penetration_dexgraspbench": np.zeros(4, np.float32)}, {"x": 0.0}

    monkeypatch.setattr(labels, "judge_metrics", fake)
    out = relabel_shard(thinned, "dexgraspbench")
    assert out.attrs["failed_sample_rows"] == [1]
    # exact on the 3 rows that passed (1 passes), the 1-row sample (passes) stands for all 3 failing ones
    assert out.attrs["judge_passed_estimate"] == {"dexgraspbench": 1 + 3.0}
    assert out.judge_counts() == {} and out.judge_estimates() == {"dexgraspbench": 4.0}


def test_bad_input_gives_clear_errors(tmp_path, capsys):
    with pytest.raises(InvalidInputError, match="not a folder"):
        relabel_dataset(tmp_path / "missing", "dexgraspbench")
    with pytest.raises(InvalidInputError, match="not an equigrasp dataset folder"):
        relabel_dataset(tmp_path, "dexgraspbench")
    assert not list(tmp_path.iterdir())  # nothing written beside a folder that is not a dataset
    write_index(tmp_path, {"hand": "shadow", "judge": "default"})
    with pytest.raises(InvalidInputError, match="holds no shards"):
        relabel_dataset(tmp_path, "dexgraspbench")
    with pytest.raises(InvalidInputError, match="labelled by the 'default' preset"):
        relabel_dataset(tmp_path, "default")
    with pytest.raises(Exception, match="unknown shake-test preset 'nojudge'"):
        relabel_dataset(tmp_path, "nojudge")
    with pytest.raises(InvalidInputError, match="backend"):
        relabel_dataset(tmp_path, "dexgraspbench", backend="threads")
    assert main(["relabel", str(tmp_path / "missing"), "--preset", "dexgraspbench"]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_the_cli_relabels_without_writing_through_a_linked_shard(tmp_path, capsys):
    source = tmp_path / "source"
    tiny_dataset(source, {SPHERE: [8]})
    copy = tmp_path / "copy"  # as `bench/diagnose.py subset` makes one: its shards link to the source's
    (copy / "shards").mkdir(parents=True)
    shard_path(copy, SPHERE).symlink_to(shard_path(source, SPHERE))
    write_index(copy, load_index(source)["info"])
    before = shard_path(source, SPHERE).read_bytes()
    assert main(["relabel", str(copy), "--preset", "dexgraspbench", "--workers", "1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["relabelled"] == 1 and summary["pass_rate_dexgraspbench"] == 1.0 and summary["pass_rate"] == 0.0
    assert shard_path(source, SPHERE).read_bytes() == before and not shard_path(copy, SPHERE).is_symlink()
    np.testing.assert_array_equal(verdict(copy, SPHERE), [1])
    assert sorted(p.name for p in copy.iterdir()) == [".synth.lock", "index.json", "shards"]
    assert load_index(copy)["info"]["commands"][-1].startswith("equigrasp relabel")


def test_new_datasets_carry_both_verdicts_and_old_folders_keep_theirs(tmp_path):
    from equigrasp.cli.synth import _also_judge
    from equigrasp.data.synthesis import SynthesisConfig
    from equigrasp.data.synthesis.runner import run_synthesis

    tiny = SynthesisConfig(batch_size=3, iterations=3, num_object_points=200, self_penetration="keypoint")
    run_synthesis("shadow", [SPHERE], tmp_path / "new", config=tiny, workers=1, stream=io.StringIO())
    shard = read_shard(shard_path(tmp_path / "new", SPHERE))
    for name in ("judge_dexgraspbench", "sim_penetration_default", "sim_penetration_dexgraspbench"):
        assert shard.metrics[name].shape == (3,), name
    assert shard.attrs["judge_presets"] == {p: preset_record(p) for p in ("default", "dexgraspbench")}
    assert load_index(tmp_path / "new")["info"]["also_judge"] == ["dexgraspbench"]
    assert relabel_dataset(tmp_path / "new", "dexgraspbench", workers=1, stream=io.StringIO())["relabelled"] == 0
    # a folder built without (as before) resumes without: the default is the folder's own presets
    run_synthesis("shadow", [SPHERE, BOX], tmp_path / "old", config=tiny, workers=1, also_judge=[],
                  stream=io.StringIO())
    shard_path(tmp_path / "old", BOX).unlink()  # as if the run had been killed before it
    log = io.StringIO()
    run_synthesis("shadow", [SPHERE, BOX], tmp_path / "old", config=tiny, workers=1, stream=log)
    assert "1 already done, 1 to make" in log.getvalue()
    assert load_index(tmp_path / "old")["info"]["also_judge"] == []
    assert "judge_dexgraspbench" not in read_shard(shard_path(tmp_path / "old", BOX)).metrics
    assert _also_judge(None) is None and _also_judge("none") == [] and _also_judge("dexgraspbench") == ["dexgraspbench"]


def test_a_shard_relabelled_after_thinning_is_not_topped_up(monkeypatch):
    import equigrasp.data.labels as labels
    from equigrasp.data.synthesis import SynthesisConfig
    from equigrasp.data.synthesis.pipeline import dexterous_shard

    tiny = SynthesisConfig(batch_size=4, iterations=3, num_object_points=200, self_penetration="keypoint")
    first = dexterous_shard("shadow", SPHERE, tiny, keep_failed=0)
    assert first.candidates > len(first.grasp)  # a few annealing steps: nothing passes, all but none dropped

    def fake(grasp, obj, presets, *, hand):
        b = len(grasp)
        return {"judge_dexgraspbench": np.zeros(b, np.float32), "sim_penetration_dexgraspbench": np.zeros(b)}, {}

    monkeypatch.setattr(labels, "judge_metrics", fake)
    relabelled = relabel_shard(first, "dexgraspbench")
    with pytest.raises(InvalidInputError, match="came from `equigrasp relabel` after it was thinned"):
        dexterous_shard("shadow", SPHERE, tiny, keep_failed=0, max_rounds=2, also_judge=["dexgraspbench"],
                        previous=relabelled)

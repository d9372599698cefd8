"""`equigrasp synth`: object selection, one shard per object, resuming, SIGKILL safety, Ray."""

from __future__ import annotations

import importlib.util
import io
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from equigrasp.data.shards import finished_objects, load_index, read_shard, shard_path
from equigrasp.data.synthesis import SynthesisConfig
from equigrasp.data.synthesis.runner import run_synthesis, select_objects
from equigrasp.errors import InvalidInputError, UnknownNameError

TINY = SynthesisConfig(batch_size=4, iterations=5, num_object_points=200, self_penetration="keypoint")
OBJECTS = ["primitives/sphere_r040", "primitives/box_x060_y060_z060"]


def test_select_objects():
    assert select_objects("primitives/sphere_r040, primitives/sphere_r040,household/mug") == [
        "primitives/sphere_r040", "household/mug"]
    assert len(select_objects("primitives")) == 26
    picked = select_objects("primitives:5")
    assert len(picked) == 5 and len(set(picked)) == 5 and picked == select_objects("primitives:5")
    for bad in ("", "nonsense", "primitives:zero"):
        with pytest.raises(InvalidInputError):
            select_objects(bad)


def test_shards_hold_every_candidate_with_labels_and_metrics(tmp_path):
    index = run_synthesis("shadow", OBJECTS, tmp_path, config=TINY, workers=1, stream=io.StringIO())
    assert set(index["objects"]) == set(OBJECTS)
    shard = read_shard(shard_path(tmp_path, OBJECTS[0]))
    assert len(shard.grasp) == 4 and shard.grasp.object_id == OBJECTS[0]
    assert set(shard.reason) <= {"passed", "push", "penetration"}
    for name in ("energy", "energy_fc", "energy_dis", "energy_pen", "energy_spen", "energy_joints",
                 "penetration", "q1", "closing_displacement"):
        assert shard.metrics[name].shape == (4,), name
    for name in ("shake_displacement", "shake_rotation", "shake_passed"):
        assert shard.metrics[name].shape == (4, 6), name
    # a grasp passes exactly when it passes every direction
    np.testing.assert_array_equal(shard.success, shard.metrics["shake_passed"].all(axis=1))
    assert shard.grasp.contacts.shape == (4, TINY.num_contacts, 3)
    assert shard.attrs["synthesis"]["iterations"] == 5


def test_rerun_skips_finished_objects_and_is_deterministic(tmp_path):
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "a", config=TINY, workers=1, stream=io.StringIO())
    path = shard_path(tmp_path / "a", OBJECTS[0])
    before = path.stat().st_mtime_ns
    log = io.StringIO()
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "a", config=TINY, workers=1, stream=log)
    assert path.stat().st_mtime_ns == before and "1 already done, 0 to make, 0 to top up" in log.getvalue()
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "b", config=TINY, workers=1, stream=io.StringIO())
    a, b = read_shard(path), read_shard(shard_path(tmp_path / "b", OBJECTS[0]))
    np.testing.assert_array_equal(a.grasp.joints.numpy(), b.grasp.joints.numpy())


def test_sigkill_loses_nothing_that_had_finished(tmp_path):
    objects = ["primitives/sphere_r040", "primitives/sphere_r030", "primitives/box_x060_y060_z060",
               "primitives/cylinder_r030_h120"]
    cmd = [sys.executable, "-m", "equigrasp.cli", "synth", "--hand", "shadow", "--objects", ",".join(objects),
           "--out", str(tmp_path), "--workers", "2", "--batch-size", "4", "--iterations", "5"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while not finished_objects(tmp_path) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its spawned pool workers
    proc.wait()
    done = finished_objects(tmp_path)
    assert 1 <= len(done) < len(objects), "the run must be killed after one object and before the last"
    stamps = {k: p.stat().st_mtime_ns for k, p in done.items()}
    stale = tmp_path / "shards" / ".primitives_cylinder_r030_h120.h5.x1y2.tmp"  # as a killed writer leaves it
    stale.write_bytes(b"half a shard")
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert rerun.returncode == 0, rerun.stderr
    after = finished_objects(tmp_path)
    assert set(after) == set(objects)
    assert all(after[k].stat().st_mtime_ns == stamps[k] for k in stamps)  # not redone
    assert not stale.exists()
    assert set(load_index(tmp_path)["objects"]) == set(objects)


def test_a_failing_object_is_recorded_and_the_others_finish(tmp_path, monkeypatch):
    import equigrasp.data.synthesis.runner as runner

    real = runner.synthesise_object

    def flaky(hand_name, object_id, *args, **kwargs):
        if object_id == OBJECTS[0]:
            raise RuntimeError("simulated crash")
        return real(hand_name, object_id, *args, **kwargs)

    monkeypatch.setattr(runner, "synthesise_object", flaky)
    log = io.StringIO()
    with pytest.raises(runner.SynthesisFailed, match="1 of 2 objects failed"):
        run_synthesis("shadow", OBJECTS, tmp_path, config=TINY, workers=1, stream=log)
    assert "FAILED (RuntimeError: simulated crash)" in log.getvalue()
    index = load_index(tmp_path)
    assert set(index["objects"]) == {OBJECTS[1]}
    assert index["info"]["failed"] == {OBJECTS[0]: "RuntimeError: simulated crash"}
    monkeypatch.setattr(runner, "synthesise_object", real)
    assert set(run_synthesis("shadow", OBJECTS, tmp_path, config=TINY, workers=1, stream=io.StringIO())["objects"]) \
        == set(OBJECTS)


def test_resuming_with_other_options_or_objects_is_refused(tmp_path):
    run_synthesis("shadow", OBJECTS[:1], tmp_path, config=TINY, workers=1, stream=io.StringIO())
    with pytest.raises(InvalidInputError, match="seed"):
        run_synthesis("shadow", OBJECTS[:1], tmp_path, config=TINY, seed=1, workers=1, stream=io.StringIO())
    with pytest.raises(InvalidInputError, match="synthesis"):
        run_synthesis("shadow", OBJECTS[:1], tmp_path, config=SynthesisConfig(batch_size=4, iterations=6,
                      num_object_points=200, self_penetration="keypoint"), workers=1, stream=io.StringIO())
    with pytest.raises(InvalidInputError, match="splits.json"):
        run_synthesis("shadow", OBJECTS, tmp_path, config=TINY, workers=1, stream=io.StringIO())


def test_bad_options_fail_before_any_work(tmp_path):
    for kwargs, error in [({"judge": "nojudge"}, UnknownNameError), ({"max_rounds": 0}, InvalidInputError),
                          ({"workers": 0}, InvalidInputError)]:
        with pytest.raises(error):
            run_synthesis("shadow", OBJECTS, tmp_path, config=TINY, stream=io.StringIO(), **kwargs)
    with pytest.raises(UnknownNameError, match="no object"):
        run_synthesis("shadow", "primitives/sphere_r999", tmp_path, config=TINY, workers=1, stream=io.StringIO())
    assert not (tmp_path / "shards").exists()


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed (equigrasp[distributed])")
def test_ray_backend_writes_the_same_shards(tmp_path):
    import ray

    ray.init(num_cpus=1, include_dashboard=False, logging_level="ERROR")
    try:
        run_synthesis("shadow", OBJECTS[:1], tmp_path / "ray", config=TINY, ray_address="local",
                      stream=io.StringIO())
    finally:
        ray.shutdown()
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "pool", config=TINY, workers=1, stream=io.StringIO())
    a = read_shard(shard_path(tmp_path / "ray", OBJECTS[0]))
    b = read_shard(shard_path(tmp_path / "pool", OBJECTS[0]))
    np.testing.assert_array_equal(a.grasp.joints.numpy(), b.grasp.joints.numpy())
    np.testing.assert_array_equal(a.success, b.success)


def test_bad_hand_fails_before_any_work(tmp_path):
    with pytest.raises(UnknownNameError):
        run_synthesis("nohand", OBJECTS, tmp_path, config=TINY, workers=1, stream=io.StringIO())
    assert not (tmp_path / "shards").exists()


def test_rounds_accumulate_until_target_or_limit():
    from equigrasp.data.synthesis.pipeline import dexterous_shard

    shard = dexterous_shard("shadow", OBJECTS[0], TINY, target_passed=10_000, max_rounds=2)
    assert len(shard.grasp) == 8 and shard.attrs["rounds"] == 2
    assert shard.metrics["shake_passed"].shape == (8, 6)
    first = dexterous_shard("shadow", OBJECTS[0], TINY)  # round 0 alone is the same batch
    np.testing.assert_array_equal(shard.grasp.joints[:4].numpy(), first.grasp.joints.numpy())
    assert not np.array_equal(shard.grasp.joints[4:].numpy(), first.grasp.joints.numpy())
    with pytest.raises(InvalidInputError, match="max_rounds"):
        dexterous_shard("shadow", OBJECTS[0], TINY, max_rounds=0)


def test_raising_the_limits_tops_up_short_shards_to_what_a_fresh_build_makes(tmp_path):
    kwargs = dict(config=TINY, workers=1, stream=io.StringIO())
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "grown", target_passed=10_000, max_rounds=1, **kwargs)
    log = io.StringIO()
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "grown", config=TINY, workers=1, stream=log,
                  target_passed=10_000, max_rounds=3)
    assert "0 to make, 1 to top up" in log.getvalue()
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "fresh", target_passed=10_000, max_rounds=3, **kwargs)
    grown = read_shard(shard_path(tmp_path / "grown", OBJECTS[0]))
    fresh = read_shard(shard_path(tmp_path / "fresh", OBJECTS[0]))
    assert grown.attrs["rounds"] == fresh.attrs["rounds"] == 3 and len(grown.grasp) == 12
    for name in ("rotation", "translation", "joints", "contacts"):
        np.testing.assert_array_equal(getattr(grown.grasp, name).numpy(), getattr(fresh.grasp, name).numpy())
    np.testing.assert_array_equal(grown.success, fresh.success)
    for name, values in fresh.metrics.items():
        np.testing.assert_array_equal(grown.metrics[name], values, err_msg=name)
    assert load_index(tmp_path / "grown")["info"]["max_rounds"] == 3
    # limits may grow, never shrink (the shards would hold more than the index says)
    with pytest.raises(InvalidInputError, match="max_rounds"):
        run_synthesis("shadow", OBJECTS[:1], tmp_path / "grown", target_passed=10_000, max_rounds=2, **kwargs)
    with pytest.raises(InvalidInputError, match="target_passed"):
        run_synthesis("shadow", OBJECTS[:1], tmp_path / "grown", target_passed=5, max_rounds=3, **kwargs)


def test_a_shard_made_with_other_options_cannot_be_extended():
    from equigrasp.data.synthesis.pipeline import dexterous_shard

    shard = dexterous_shard("shadow", OBJECTS[0], TINY)
    with pytest.raises(InvalidInputError, match="other options"):
        dexterous_shard("shadow", OBJECTS[0], TINY, seed=1, max_rounds=2, previous=shard)
    with pytest.raises(InvalidInputError, match="other options"):
        dexterous_shard("shadow", OBJECTS[1], TINY, max_rounds=2, previous=shard)


def test_top_up_through_the_process_pool(tmp_path):
    kwargs = dict(config=TINY, stream=io.StringIO(), target_passed=10_000)
    run_synthesis("shadow", OBJECTS, tmp_path / "grown", max_rounds=1, workers=1, **kwargs)
    shard_path(tmp_path / "grown", OBJECTS[1]).unlink()  # as if that object had never been made
    log = io.StringIO()
    run_synthesis("shadow", OBJECTS, tmp_path / "grown", config=TINY, stream=log, target_passed=10_000,
                  max_rounds=2, workers=2)  # one object to make, one to top up, in two spawned workers
    assert "1 to make, 1 to top up" in log.getvalue()
    run_synthesis("shadow", OBJECTS, tmp_path / "fresh", max_rounds=2, workers=1, **kwargs)
    for object_id in OBJECTS:
        grown = read_shard(shard_path(tmp_path / "grown", object_id))
        fresh = read_shard(shard_path(tmp_path / "fresh", object_id))
        assert grown.attrs["rounds"] == 2
        np.testing.assert_array_equal(grown.grasp.joints.numpy(), fresh.grasp.joints.numpy())
        np.testing.assert_array_equal(grown.success, fresh.success)


def test_keep_failed_thins_new_finished_and_topped_up_shards_alike(tmp_path):
    kwargs = dict(config=TINY, workers=1, target_passed=10_000)
    full = run_synthesis("shadow", OBJECTS[:1], tmp_path / "full", max_rounds=2, stream=io.StringIO(), **kwargs)
    fresh = run_synthesis("shadow", OBJECTS[:1], tmp_path / "fresh", max_rounds=2, keep_failed=1,
                          stream=io.StringIO(), **kwargs)
    entry = fresh["objects"][OBJECTS[0]]
    assert entry["candidates"] == 8 == full["objects"][OBJECTS[0]]["grasps"]
    whole = read_shard(shard_path(tmp_path / "full", OBJECTS[0]))
    keep = np.sort(np.concatenate([np.flatnonzero(whole.success), np.flatnonzero(~whole.success)[:1]]))
    assert entry["grasps"] == len(keep) < 8
    expected = {"joints": whole.grasp.joints[keep.tolist()].numpy(), "success": whole.success[keep]}

    log = io.StringIO()  # a limit above the failing count drops nothing but records the counts
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "full", max_rounds=2, keep_failed=100, stream=log, **kwargs)
    assert "1 thinned to 100 failing grasps" in log.getvalue()
    roomy = read_shard(shard_path(tmp_path / "full", OBJECTS[0]))
    assert len(roomy.grasp) == 8 and roomy.attrs["candidates"] == 8 and roomy.attrs["keep_failed"] == 100
    log = io.StringIO()  # a rerun with a smaller keep_failed thins the finished shard, synthesising nothing
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "full", max_rounds=2, keep_failed=1, stream=log, **kwargs)
    assert "0 to make, 0 to top up, 1 thinned to 1 failing grasps" in log.getvalue()
    log = io.StringIO()
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "full", max_rounds=2, keep_failed=1, stream=log, **kwargs)
    assert "thinned" not in log.getvalue()  # already thinned to 1
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "grown", max_rounds=1, keep_failed=1, stream=io.StringIO(),
                  **kwargs)
    run_synthesis("shadow", OBJECTS[:1], tmp_path / "grown", max_rounds=2, keep_failed=1, stream=io.StringIO(),
                  **kwargs)  # topped up: the second round's failing grasps are dropped as a fresh build drops them
    for name in ("fresh", "full", "grown"):
        shard = read_shard(shard_path(tmp_path / name, OBJECTS[0]))
        np.testing.assert_array_equal(shard.grasp.joints.numpy(), expected["joints"], err_msg=name)
        np.testing.assert_array_equal(shard.success, expected["success"], err_msg=name)
        assert shard.candidates == 8 and shard.reason_counts() == whole.reason_counts(), name
        assert shard.attrs["rounds"] == 2 and shard.attrs["keep_failed"] == 1, name
    # what was dropped cannot come back
    for more in (None, 2):
        with pytest.raises(InvalidInputError, match="keep_failed"):
            run_synthesis("shadow", OBJECTS[:1], tmp_path / "fresh", max_rounds=2, keep_failed=more,
                          stream=io.StringIO(), **kwargs)
    with pytest.raises(InvalidInputError, match="keep_failed"):
        run_synthesis("shadow", OBJECTS[:1], tmp_path / "bad", max_rounds=1, keep_failed=-1, stream=io.StringIO(),
                      **kwargs)


def test_a_thinned_shard_keeps_its_limit_when_extended():
    from equigrasp.data.shards import thin_failed
    from equigrasp.data.synthesis.pipeline import dexterous_shard

    first = thin_failed(dexterous_shard("shadow", OBJECTS[0], TINY), 1)
    with pytest.raises(InvalidInputError, match="kept only 1 failing"):
        dexterous_shard("shadow", OBJECTS[0], TINY, max_rounds=2, keep_failed=2, previous=first)
    grown = dexterous_shard("shadow", OBJECTS[0], TINY, max_rounds=2, previous=first)  # inherits 1
    fresh = dexterous_shard("shadow", OBJECTS[0], TINY, max_rounds=2, keep_failed=1)
    assert grown.attrs["keep_failed"] == 1 and grown.candidates == fresh.candidates == 8
    np.testing.assert_array_equal(grown.grasp.joints.numpy(), fresh.grasp.joints.numpy())


def test_panda_shards_are_thinned_too(tmp_path, monkeypatch):
    from test_data_shards import make_shard

    import equigrasp.data.synthesis.antipodal as antipodal
    from equigrasp.data.synthesis.runner import synthesise_object

    monkeypatch.setattr(antipodal, "panda_shard", lambda object_id, *a, **k: make_shard(object_id, b=6))
    entry = synthesise_object("panda", OBJECTS[0], str(tmp_path), None, 0, "default", keep_failed=1)
    shard = read_shard(shard_path(tmp_path, OBJECTS[0]))
    assert entry["candidates"] == shard.candidates == 6 and len(shard.grasp) == entry["grasps"] == 4
    assert shard.success.sum() == 3 and shard.attrs["keep_failed"] == 1


def test_the_index_records_every_command_that_built_the_folder(tmp_path):
    from equigrasp.data.card import dataset_card

    kwargs = dict(config=TINY, workers=1, target_passed=10_000, stream=io.StringIO())
    run_synthesis("shadow", OBJECTS, tmp_path, max_rounds=1, info={"command": "synth all"}, **kwargs)
    run_synthesis("shadow", OBJECTS[1:], tmp_path, max_rounds=2, info={"command": "synth one more round"}, **kwargs)
    run_synthesis("shadow", OBJECTS[1:], tmp_path, max_rounds=2, info={"command": "synth one more round"}, **kwargs)
    info = load_index(tmp_path)["info"]
    assert info["commands"] == ["synth all", "synth one more round"] and info["objects"] == OBJECTS
    assert [read_shard(shard_path(tmp_path, i)).attrs["rounds"] for i in OBJECTS] == [1, 2]
    card = dataset_card(tmp_path, "tiny")
    assert "these commands, in this order" in card and "synth all\nsynth one more round\n" in card
    run_synthesis("shadow", OBJECTS, tmp_path, max_rounds=2, **kwargs)  # from Python: recorded as the call
    assert load_index(tmp_path)["info"]["commands"][-1].startswith("run_synthesis('shadow', ")


def test_scaled_instances_second_judge_and_pinned_splits(tmp_path):
    from equigrasp.data.dataset import load_splits, save_splits
    from equigrasp.data.splits import load_subsets
    from equigrasp.objects import load_object
    from equigrasp.sim import judge_grasps

    earlier = tmp_path / "v1"
    save_splits(earlier, {"train": [OBJECTS[0]], "val": [], "test": [OBJECTS[1]]})
    kwargs = dict(config=TINY, workers=1, scales=[0.8, 1.25], also_judge=["dexgraspbench"], splits_from=earlier)
    log = io.StringIO()
    index = run_synthesis("shadow", OBJECTS + ["primitives/sphere_r020"], tmp_path / "v2", stream=log, **kwargs)
    dropped = {"primitives/sphere_r020@0.80": "longest extent < 40 mm (32 mm)"}  # 40 mm x 0.8
    assert index["info"]["out_of_range"]["objects"] == dropped and index["info"]["out_of_range"]["count"] == 1
    assert "1 of 9 objects left out, outside the hand's graspable range: 1 longest extent < 40 mm" in log.getvalue()
    built = {f"{b}{s}" for b in OBJECTS + ["primitives/sphere_r020"] for s in ("", "@0.80", "@1.25")} - set(dropped)
    assert set(index["objects"]) == built
    made = [line.split(":")[0].strip() for line in log.getvalue().splitlines() if line.startswith("  ")]
    assert set(made[:3]) == {OBJECTS[1], f"{OBJECTS[1]}@0.80", f"{OBJECTS[1]}@1.25"}  # the test split first

    object_id = f"{OBJECTS[0]}@1.25"
    shard = read_shard(shard_path(tmp_path / "v2", object_id))
    verdict = shard.metrics["judge_dexgraspbench"]
    assert verdict.shape == (4,) and verdict.dtype == np.float32 and set(np.unique(verdict)) <= {0.0, 1.0}
    again = judge_grasps(shard.grasp, load_object(object_id), "dexgraspbench", backend="serial")
    np.testing.assert_array_equal(verdict, [r.success for r in again])  # the verdict of the stored grasps
    assert shard.attrs["also_judge"] == ["dexgraspbench"] and shard.attrs["judge_passed"] == {
        "dexgraspbench": int(verdict.sum())} == index["objects"][object_id]["judge_passed"]
    assert shard.attrs["also_judge_seconds"]["dexgraspbench"] > 0

    splits = load_splits(tmp_path / "v2")
    assert splits["test"] == sorted(f"{OBJECTS[1]}{s}" for s in ("", "@0.80", "@1.25"))
    assert {f"{OBJECTS[0]}{s}" for s in ("", "@0.80", "@1.25")} <= set(splits["train"])
    assert load_subsets(tmp_path / "v2")["train_1"] == sorted(f"{OBJECTS[0]}{s}" for s in ("", "@0.80", "@1.25"))

    log = io.StringIO()
    run_synthesis("shadow", OBJECTS + ["primitives/sphere_r020"], tmp_path / "v2", stream=log, **kwargs)
    assert "8 already done, 0 to make" in log.getvalue()
    save_splits(tmp_path / "other", {"train": OBJECTS, "val": [], "test": []})
    for change, key in (({"also_judge": []}, "also_judge"), ({"splits_from": tmp_path / "other"}, "splits_from")):
        with pytest.raises(InvalidInputError, match=key):
            run_synthesis("shadow", OBJECTS, tmp_path / "v2", stream=io.StringIO(), **(kwargs | change))


def test_a_second_judge_survives_top_ups_and_refuses_shards_judged_otherwise():
    from equigrasp.data.synthesis.pipeline import dexterous_shard

    first = dexterous_shard("shadow", OBJECTS[0], TINY, also_judge=["dexgraspbench"], keep_failed=1)
    grown = dexterous_shard("shadow", OBJECTS[0], TINY, also_judge=["dexgraspbench"], max_rounds=2, previous=first)
    fresh = dexterous_shard("shadow", OBJECTS[0], TINY, also_judge=["dexgraspbench"], max_rounds=2, keep_failed=1)
    np.testing.assert_array_equal(grown.metrics["judge_dexgraspbench"], fresh.metrics["judge_dexgraspbench"])
    assert grown.attrs["judge_passed"] == fresh.attrs["judge_passed"] and grown.candidates == 8
    with pytest.raises(InvalidInputError, match="other options"):
        dexterous_shard("shadow", OBJECTS[0], TINY, max_rounds=2, previous=first)
    for bad in (["default"], ["dexgraspbench", "dexgraspbench"], "dexgraspbench"):
        with pytest.raises(InvalidInputError, match="also_judge"):
            dexterous_shard("shadow", OBJECTS[0], TINY, also_judge=bad)


def test_bad_scales_and_judges_fail_before_any_work(tmp_path, capsys):
    from equigrasp.cli import main

    base = ["synth", "--hand", "shadow", "--objects", OBJECTS[0], "--out", str(tmp_path), "--workers", "1"]
    for extra, message in ((["--scales", "0.8,big"], "comma-separated numbers"),
                           (["--scales", "1.0"], "not be 1.00"), (["--scales", "0.1"], "0.25, 4.00"),
                           (["--also-judge", "default"], "not the judge"), (["--also-judge", "nojudge"], "nojudge"),
                           (["--splits-from", str(tmp_path / "none")], "no splits.json")):
        assert main(base + extra) == 2
        assert message in capsys.readouterr().err, extra
    with pytest.raises(InvalidInputError, match="graspable range of shadow"):
        run_synthesis("shadow", "primitives/sphere_r020@0.80", tmp_path, config=TINY, workers=1, stream=io.StringIO())
    assert not (tmp_path / "shards").exists()


def test_only_makes_the_named_split_first_and_may_use_another_config(tmp_path):
    import dataclasses

    from equigrasp.data.dataset import load_splits, save_splits

    earlier = tmp_path / "v1"
    save_splits(earlier, {"train": [OBJECTS[0]], "val": [], "test": [OBJECTS[1]]})
    out = tmp_path / "v2"
    kwargs = dict(config=TINY, workers=1, scales=[1.25], splits_from=earlier, max_rounds=2, target_passed=100)
    log = io.StringIO()
    index = run_synthesis("shadow", OBJECTS, out, only=["train_1"], stream=log, **kwargs)
    train = set(load_splits(out)["train"])
    assert set(index["objects"]) == train == {OBJECTS[0], f"{OBJECTS[0]}@1.25"}  # test not made yet
    with pytest.raises(InvalidInputError, match="no such split or subset; choose from test, train, train_1, val"):
        run_synthesis("shadow", OBJECTS, out, only=["train_2"], stream=io.StringIO(), **kwargs)

    other = dataclasses.replace(TINY, iterations=6)
    with pytest.raises(InvalidInputError, match="synthesis differ"):  # without --only the folder's config holds
        run_synthesis("shadow", OBJECTS, out, stream=io.StringIO(), **(kwargs | {"config": other}))
    with pytest.raises(InvalidInputError, match="made with another synthesis config"):  # a top-up would mix them
        run_synthesis("shadow", OBJECTS, out, only=["train"], stream=io.StringIO(),
                      **(kwargs | {"config": other, "max_rounds": 3}))
    index = run_synthesis("shadow", OBJECTS, out, only=["test"], stream=io.StringIO(), **(kwargs | {"config": other}))
    assert set(index["objects"]) == train | set(load_splits(out)["test"])
    assert read_shard(shard_path(out, OBJECTS[1])).attrs["synthesis"]["iterations"] == 6
    assert read_shard(shard_path(out, OBJECTS[0])).attrs["synthesis"]["iterations"] == 5
    info = load_index(out)["info"]
    assert info["synthesis"]["iterations"] == 5  # the folder's: its first run's
    assert [(p["only"], p["synthesis"]["iterations"]) for p in info["parts"]] == [(["train_1"], 5), (["test"], 6)]
    log = io.StringIO()  # the first run's options resume the folder: everything is done
    run_synthesis("shadow", OBJECTS, out, stream=log, **kwargs)
    assert "4 already done, 0 to make" in log.getvalue()
    assert [p["only"] for p in load_index(out)["info"]["parts"]] == [["train_1"], ["test"]]
    run_synthesis("shadow", OBJECTS, out, only=["test"], stream=io.StringIO(), **(kwargs | {"config": other}))
    assert [p["only"] for p in load_index(out)["info"]["parts"]] == [["train_1"], ["test"]]  # not twice
    from equigrasp.data.card import dataset_card

    card = dataset_card(out, "v2")
    assert "Parts (`synth --only`" in card and "`--only train_1`: preset `?`" in card  # a Python call names no preset


def test_the_labelling_judge_is_chosen_by_its_registry_name(tmp_path, capsys):
    from equigrasp.cli import main
    from equigrasp.data.synthesis.runner import check_label_judge, label_judges
    from equigrasp.eval.judges import JUDGES

    for hand in ("shadow", "allegro", "leap", "panda"):
        assert set(label_judges(hand)) <= set(JUDGES)
    assert check_label_judge("panda", None) == "lift" and check_label_judge("shadow", None) == "shake"
    with pytest.raises(InvalidInputError, match="cannot label shadow grasps; choose shake"):
        run_synthesis("shadow", OBJECTS, tmp_path, config=TINY, judge_name="lift", workers=1, stream=io.StringIO())
    assert not (tmp_path / "shards").exists()
    code = main(["synth", "--hand", "shadow", "--objects", OBJECTS[0], "--out", str(tmp_path), "--judge-name", "lift"])
    assert code == 2 and "cannot label shadow grasps" in capsys.readouterr().err
    code = main(["synth", "--hand", "panda", "--objects", OBJECTS[0], "--out", str(tmp_path), "--judge-name", "drop"])
    assert code == 2 and "invalid choice: 'drop' (choose from 'shake', 'lift')" in capsys.readouterr().err
    assert not (tmp_path / "shards").exists()


def test_panda_shards_are_labelled_by_the_named_judge_and_resumes_keep_it(tmp_path, monkeypatch):
    import json

    import equigrasp.data.synthesis.antipodal as antipodal

    monkeypatch.setattr(antipodal, "DATASET_CONFIG", antipodal.DATASET_CONFIG.replace(num_candidates=6))
    box = "primitives/box_x100_y060_z025"
    kwargs = dict(workers=1, stream=io.StringIO())
    run_synthesis("panda", [box], tmp_path / "lift", **kwargs)
    run_synthesis("panda", [box], tmp_path / "shake", judge_name="shake", **kwargs)
    lift, shake = (read_shard(shard_path(tmp_path / name, box)) for name in ("lift", "shake"))
    np.testing.assert_array_equal(lift.grasp.joints.numpy(), shake.grasp.joints.numpy())  # the same candidates
    assert lift.attrs["judge_name"] == "lift" and shake.attrs["judge_name"] == "shake"
    np.testing.assert_array_equal(shake.success, shake.metrics["judge_default"] == 1)  # the shake test's verdicts
    np.testing.assert_array_equal(shake.metrics["judge_lift"] == 1, lift.success)  # the lift test's, kept
    assert set(shake.reason) <= {"passed", "push", "penetration"}
    assert load_index(tmp_path / "shake")["info"]["judge_name"] == "shake"
    with pytest.raises(InvalidInputError, match="judge_name"):
        run_synthesis("panda", [box], tmp_path / "shake", **kwargs)  # the default, lift, on a shake-labelled folder
    index = json.loads((tmp_path / "lift" / "index.json").read_text())
    del index["info"]["judge_name"]  # as written before the option existed: the hand's default
    (tmp_path / "lift" / "index.json").write_text(json.dumps(index))
    run_synthesis("panda", [box], tmp_path / "lift", judge_name="lift", **kwargs)
    with pytest.raises(InvalidInputError, match="judge_name='lift'"):
        run_synthesis("panda", [box], tmp_path / "lift", judge_name="shake", **kwargs)

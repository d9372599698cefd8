"""Dataset shards and the index: round trips, completeness on disk, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from equigrasp.data.shards import (
    Shard,
    finished_objects,
    load_index,
    read_shard,
    shard_path,
    shard_stem,
    thin_failed,
    write_index,
    write_shard,
)
from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand


def make_shard(object_id="primitives/sphere_r040", b=5, seed=0) -> Shard:
    hand = get_hand("shadow")
    g = torch.Generator().manual_seed(seed)
    lo, hi = hand.joint_limits.unbind(-1)
    q = lo + (hi - lo) * torch.rand(b, hand.dof, generator=g)
    from equigrasp.geometry.so3 import random_rotation

    grasp = Grasp("shadow", random_rotation(b, generator=g), torch.randn(b, 3, generator=g) * 0.1, q,
                  hand.joint_names, object_id=object_id)
    success = np.arange(b) % 2 == 0
    reason = tuple("passed" if s else "push" for s in success)
    metrics = {"penetration": np.linspace(0, 0.004, b), "shake_displacement": np.ones((b, 6)) * 0.01}
    return Shard(grasp, success, reason, metrics, {"seed": seed, "seconds": 1.5})


def test_shard_round_trip_and_grasp_file_compatibility(tmp_path):
    shard = make_shard()
    path = write_shard(shard_path(tmp_path, shard.object_id), shard)
    assert path.name == "primitives_sphere_r040.h5"
    back = read_shard(path)
    assert back.object_id == shard.object_id and back.reason == shard.reason
    np.testing.assert_array_equal(back.success, shard.success)
    torch.testing.assert_close(back.grasp.joints, shard.grasp.joints)
    np.testing.assert_allclose(back.metrics["shake_displacement"], 0.01, atol=1e-7)
    assert back.attrs == {"seed": 0, "seconds": 1.5}
    assert len(back.passed()) == 3
    assert len(Grasp.load(path)) == 5  # a shard is a grasp file


def test_index_is_rebuilt_from_complete_shards_only(tmp_path):
    for i, name in enumerate(["primitives/sphere_r040", "household/mug"]):
        write_shard(shard_path(tmp_path, name), make_shard(name, seed=i))
    (tmp_path / "shards" / ".primitives_box.h5.abc.tmp").write_bytes(b"half a file")  # killed writer
    (tmp_path / "shards" / "garbage.h5").write_bytes(b"not hdf5")
    assert set(finished_objects(tmp_path)) == {"primitives/sphere_r040", "household/mug"}
    index = write_index(tmp_path, {"command": "test"})
    assert index["objects"]["household/mug"]["passed"] == 3
    assert index["objects"]["household/mug"]["file"] == "shards/household_mug.h5"
    assert load_index(tmp_path)["info"] == {"command": "test"}
    write_index(tmp_path)  # keeps the info
    assert json.loads((tmp_path / "index.json").read_text())["info"] == {"command": "test"}


def test_shard_errors(tmp_path):
    with pytest.raises(InvalidInputError, match="not an equigrasp dataset folder"):
        load_index(tmp_path)
    (tmp_path / "index.json").write_text('{"format": "other"}')
    with pytest.raises(InvalidInputError, match="not an equigrasp dataset index"):
        load_index(tmp_path)
    shard = make_shard()
    shard.grasp.save(tmp_path / "plain.h5")
    with pytest.raises(InvalidInputError, match="not a dataset shard"):
        read_shard(tmp_path / "plain.h5")
    with pytest.raises(InvalidInputError, match="success"):
        Shard(shard.grasp, shard.success[:2], shard.reason, {}, {})
    assert shard_stem("../../etc/x") == "_.._etc_x"


def test_thinning_keeps_every_pass_and_the_first_failing_ones_and_counts_all(tmp_path):
    shard = make_shard(b=9)  # rows 0, 2, 4, 6, 8 pass; 1, 3, 5, 7 fail ("push")
    thin = thin_failed(shard, 2)
    np.testing.assert_array_equal(thin.grasp.joints.numpy(), shard.grasp.joints[[0, 1, 2, 3, 4, 6, 8]].numpy())
    np.testing.assert_array_equal(thin.metrics["penetration"], shard.metrics["penetration"][[0, 1, 2, 3, 4, 6, 8]])
    assert thin.reason == ("passed", "push", "passed", "push", "passed", "passed", "passed")
    assert thin.candidates == 9 and len(thin.grasp) == 7 and thin.success.sum() == 5
    assert thin.reason_counts() == {"passed": 5, "push": 4} == shard.reason_counts()
    back = read_shard(write_shard(shard_path(tmp_path, shard.object_id), thin))
    assert back.candidates == 9 and back.reason_counts() == {"passed": 5, "push": 4}
    assert back.attrs["keep_failed"] == 2 and back.reason == thin.reason
    # thinning is consistent: thin(thin(s, 2), 1) == thin(s, 1), and thinning again changes nothing
    once, twice = thin_failed(shard, 1), thin_failed(thin, 1)
    np.testing.assert_array_equal(once.grasp.joints.numpy(), twice.grasp.joints.numpy())
    assert once.attrs == twice.attrs and once.reason == twice.reason
    assert len(thin_failed(thin, 2).grasp) == 7 and len(thin_failed(shard, 0).grasp) == 5
    assert thin_failed(once, 3).attrs["keep_failed"] == 1  # what thinning dropped stays dropped
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(InvalidInputError, match="keep_failed"):
            thin_failed(shard, bad)


def test_reasons_are_stored_compressed_and_read_back_as_str(tmp_path):
    import h5py

    shard = make_shard(b=4)
    shard = Shard(shard.grasp, shard.success, ("passed", "push", "passed", "pénétration"), shard.metrics, {})
    path = write_shard(shard_path(tmp_path, shard.object_id), shard)
    with h5py.File(path) as f:
        assert f["labels/reason"].compression == "gzip"
    assert read_shard(path).reason == shard.reason


def test_thinning_keeps_every_grasp_that_passes_any_judge_and_counts_each_judge(tmp_path):
    shard = make_shard(b=9)  # rows 0, 2, 4, 6, 8 pass the judge
    other = np.array([0, 1, 0, 0, 0, 1, 1, 0, 0], dtype=np.float32)  # a second judge passes rows 1, 5, 6
    shard = Shard(shard.grasp, shard.success, shard.reason, shard.metrics | {"judge_dexgraspbench": other},
                  shard.attrs)
    assert shard.judge_counts() == {"dexgraspbench": 3}
    np.testing.assert_array_equal(shard.passes_any(), [1, 1, 1, 0, 1, 1, 1, 0, 1])
    thin = thin_failed(shard, 1)  # rows 3 and 7 fail both judges: row 3 is kept
    np.testing.assert_array_equal(thin.grasp.joints.numpy(), shard.grasp.joints[[0, 1, 2, 3, 4, 5, 6, 8]].numpy())
    assert thin.attrs["judge_passed"] == {"dexgraspbench": 3} and thin.candidates == 9
    back = read_shard(write_shard(shard_path(tmp_path, shard.object_id), thin_failed(thin, 0)))
    assert len(back.grasp) == 7 and back.judge_counts() == {"dexgraspbench": 3}
    np.testing.assert_array_equal(back.judge_verdicts()["dexgraspbench"], other[[0, 1, 2, 4, 5, 6, 8]] > 0)
    assert write_index(tmp_path)["objects"][shard.object_id]["judge_passed"] == {"dexgraspbench": 3}
    # a shard thinned before the counts were recorded cannot tell them
    old = Shard(thin.grasp, thin.success, thin.reason, thin.metrics, {"keep_failed": 1, "candidates": 9})
    assert old.judge_counts() is None and "judge_passed" not in thin_failed(old, 0).attrs
    assert make_shard().judge_counts() == {}  # no judge_* verdicts

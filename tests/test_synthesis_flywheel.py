"""Flywheel starts: moving grasps between objects, the training-only grasp library, flywheel shards."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import pytest
import torch

from equigrasp.data.dataset import save_splits
from equigrasp.data.shards import Shard, read_shard, shard_path, write_index, write_shard
from equigrasp.data.synthesis import SynthesisConfig
from equigrasp.data.synthesis.flywheel import (
    IDENTITY_FRAME,
    GraspLibrary,
    align_grasps,
    principal_frame,
    rescaled_frame,
)
from equigrasp.data.synthesis.pipeline import dexterous_shard
from equigrasp.data.synthesis.runner import run_synthesis
from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import exp
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand

TINY = SynthesisConfig(batch_size=6, iterations=4, num_object_points=200, self_penetration="keypoint",
                       first_step=2, annealing_period=2, step_size_period=2)
TRAIN, TEST = "primitives/sphere_r040", "primitives/box_x060_y060_z060"


def grasps(n: int = 5, seed: int = 0, contacts: bool = True) -> Grasp:
    g = torch.Generator().manual_seed(seed)
    hand = get_hand("shadow")
    return Grasp("shadow", exp(torch.randn(n, 3, generator=g, dtype=torch.float64)),
                 0.1 * torch.randn(n, 3, generator=g, dtype=torch.float64),
                 torch.zeros(n, hand.dof, dtype=torch.float64), hand.joint_names,
                 contacts=0.05 * torch.randn(n, 4, 3, generator=g, dtype=torch.float64) if contacts else None)


def cloud(seed: int = 0) -> np.ndarray:
    """An anisotropic, skewed point cloud (distinct principal axes, third moments away from 0)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(2000, 3)) * [0.06, 0.03, 0.015]
    return x + 0.5 * x ** 2 / [0.06, 0.03, 0.015] * [0.06, 0.03, 0.015] + [0.01, -0.02, 0.03]


@pytest.mark.parametrize("stretch", [False, True])
def test_moving_an_objects_grasps_onto_itself_is_the_identity(stretch):
    frame = principal_frame(cloud())
    source = grasps()
    moved = align_grasps(source, frame, frame, stretch=stretch)
    torch.testing.assert_close(moved.rotation.double(), source.rotation, atol=1e-6, rtol=0)
    torch.testing.assert_close(moved.translation.double(), source.translation, atol=1e-6, rtol=0)


@pytest.mark.parametrize("stretch", [False, True])
def test_a_rotated_copy_of_an_object_gets_the_rotated_grasps(stretch):
    points = cloud()
    turn = exp(torch.tensor([0.3, -1.1, 2.0], dtype=torch.float64))
    shift = torch.tensor([0.2, -0.1, 0.05], dtype=torch.float64)
    moved_points = points @ turn.numpy().T + shift.numpy()
    source = grasps()
    moved = align_grasps(source, principal_frame(points), principal_frame(moved_points), stretch=stretch)
    expected = source.transform(turn, shift)
    torch.testing.assert_close(moved.rotation.double(), expected.rotation, atol=1e-5, rtol=0)
    torch.testing.assert_close(moved.translation.double(), expected.translation, atol=1e-5, rtol=0)
    torch.testing.assert_close(moved.joints.double(), source.joints)


def test_a_scaled_copy_moves_each_hand_with_its_contacts():
    source = grasps()
    moved = align_grasps(source, IDENTITY_FRAME, rescaled_frame(IDENTITY_FRAME, 1.25), stretch=True)
    anchor = source.contacts.mean(1)
    torch.testing.assert_close(moved.rotation.double(), source.rotation, atol=1e-6, rtol=0)
    torch.testing.assert_close(moved.translation.double(), source.translation + 0.25 * anchor, atol=1e-6, rtol=0)
    # without contacts the root position is the anchor: t' = 1.25 t
    bare = align_grasps(grasps(contacts=False), IDENTITY_FRAME, rescaled_frame(IDENTITY_FRAME, 1.25), stretch=True)
    torch.testing.assert_close(bare.translation.double(), 1.25 * grasps(contacts=False).translation, atol=1e-6, rtol=0)


def test_flips_must_be_a_proper_rotation():
    frame = principal_frame(cloud())
    with pytest.raises(InvalidInputError, match="product is \\+1"):
        align_grasps(grasps(), frame, frame, flip=(1, 1, -1))
    flipped = align_grasps(grasps(), frame, frame, flip=(1, -1, -1))
    assert torch.allclose(torch.linalg.det(flipped.rotation.double()), torch.ones(5, dtype=torch.float64), atol=1e-5)


def dataset(root, splits: dict[str, list[str]]):
    """A dataset folder whose shards hold a few 'passing' grasps per object (no synthesis)."""
    for k, object_id in enumerate(sorted({i for ids in splits.values() for i in ids})):
        g = dataclasses.replace(grasps(4, seed=k), object_id=object_id)
        g = g.to(torch.float32)
        success = np.array([True, True, False, True])
        write_shard(shard_path(root, object_id), Shard(g, success, ("passed", "passed", "push", "passed"), {}, {}))
    save_splits(root, splits)
    write_index(root, {"hand": "shadow"})
    return root


def test_the_library_draws_only_on_training_objects(tmp_path):
    library = GraspLibrary(dataset(tmp_path, {"train": [TRAIN, "household/mug"], "val": [], "test": [TEST]}))
    assert library.ids == sorted([TRAIN, "household/mug"]) and len(library.passing(TRAIN)) == 3
    assert library.sources(TRAIN + "@0.80") == ("scale", [TRAIN])
    rule, ids = library.sources(TEST)  # a test object draws on the nearest training objects
    assert rule == "nearest" and TEST not in ids
    assert library.sources(TEST + "@1.25")[0] == "nearest"  # its own scale is a test object: never a source
    with pytest.raises(InvalidInputError, match="not a dataset folder"):
        GraspLibrary(tmp_path / "nothing")


def test_starts_are_deterministic_and_jittered(tmp_path):
    from equigrasp.objects import load_object

    hand = get_hand("shadow")
    library = GraspLibrary(dataset(tmp_path, {"train": [TRAIN], "val": [], "test": []}))
    obj = load_object(TRAIN + "@0.80")
    pool, info = library.pool(TRAIN + "@0.80", obj)
    assert info == {"rule": "scale", "sources": [TRAIN]} and len(pool) == 3
    a = library.starts(TRAIN + "@0.80", obj, hand, TINY, torch.Generator().manual_seed(1))
    b = library.starts(TRAIN + "@0.80", obj, hand, TINY, torch.Generator().manual_seed(1))
    assert len(a) == TINY.batch_size and a.object_id == TRAIN + "@0.80"
    torch.testing.assert_close(a.translation, b.translation, rtol=0, atol=0)
    still = library.starts(TRAIN + "@0.80", obj, hand, dataclasses.replace(
        TINY, start_rotation_jitter=0.0, start_translation_jitter=0.0, start_joint_jitter=0.0),
        torch.Generator().manual_seed(1))
    nearest = torch.cdist(still.translation.float(), pool.translation.float()).min(1).values
    assert float(nearest.max()) < 1e-6 and float((a.translation - still.translation).abs().max()) > 1e-4


def test_a_flywheel_shard_records_its_sources_and_resumes_only_with_them(tmp_path):
    source = dataset(tmp_path / "source", {"train": [TRAIN], "val": [], "test": []})
    library = GraspLibrary(source)
    shard = dexterous_shard("shadow", TRAIN + "@0.80", TINY, library=library)
    assert shard.attrs["method"] == "flywheel-annealing" and shard.attrs["synthesised"] == 6
    assert shard.attrs["flywheel"] == {"from": str(source), "rule": "scale", "sources": [TRAIN]}
    again = dexterous_shard("shadow", TRAIN + "@0.80", TINY, library=library)
    np.testing.assert_array_equal(shard.grasp.joints.numpy(), again.grasp.joints.numpy())
    topped = dexterous_shard("shadow", TRAIN + "@0.80", TINY, library=library, max_rounds=2, previous=shard)
    assert topped.attrs["rounds"] == 2
    with pytest.raises(InvalidInputError, match="other options"):
        dexterous_shard("shadow", TRAIN + "@0.80", TINY, max_rounds=2, previous=shard)  # no flywheel now


def test_synth_refuses_to_feed_a_build_from_itself_and_records_the_source(tmp_path):
    source = dataset(tmp_path / "source", {"train": [TRAIN], "val": [], "test": []})
    with pytest.raises(InvalidInputError, match="folder being built"):
        run_synthesis("shadow", [TRAIN], source, config=TINY, flywheel_from=source, stream=io.StringIO())
    with pytest.raises(InvalidInputError, match="not a dataset folder"):
        run_synthesis("shadow", [TRAIN], tmp_path / "out", config=TINY, flywheel_from=tmp_path / "none",
                      stream=io.StringIO())
    out = tmp_path / "out"
    index = run_synthesis("shadow", [TRAIN + "@1.25"], out, config=TINY, flywheel_from=source, workers=1,
                          stream=io.StringIO())
    assert index["info"]["flywheel_from"] == str(source)
    assert read_shard(shard_path(out, TRAIN + "@1.25")).attrs["flywheel"]["sources"] == [TRAIN]
    with pytest.raises(InvalidInputError, match="needs starts"):  # a part-way schedule from the random start
        run_synthesis("shadow", [TRAIN + "@1.25"], out, config=TINY, workers=1, stream=io.StringIO())
    other = dataset(tmp_path / "other", {"train": [TRAIN], "val": [], "test": []})
    with pytest.raises(InvalidInputError, match="flywheel_from"):  # a resume must name the same source
        run_synthesis("shadow", [TRAIN + "@1.25"], out, config=TINY, flywheel_from=other, workers=1,
                      stream=io.StringIO())
    assert json.loads((out / "index.json").read_text())["info"]["synthesis"]["first_step"] == 2

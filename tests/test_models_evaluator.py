"""The shared grasp evaluator: invariance to a joint rigid motion, what it reads, training, files, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import random_rotation
from equigrasp.methods.evaluator_training import auc_within, train_evaluator
from equigrasp.methods.training import TrainConfig
from equigrasp.models.evaluator import EvaluatorConfig, GraspEvaluator, is_evaluator, top_k_success
from test_data_dataset import build_dataset, random_grasps

pytestmark = pytest.mark.usefixtures("one_thread")
TINY = EvaluatorConfig(hand="shadow", num_points=64, local_points=16, point_width=16, width=32, depth=2, dropout=0.0)


def cloud(n: int = 96, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    normals = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=1)
    return torch.cat([0.04 * normals, normals], dim=1)  # a sphere of 4 cm with its outward normals


def grasps(b: int = 5, seed: int = 1):
    return random_grasps("shadow", "primitives/sphere_r040", b, seed)


def evaluator(seed: int = 0) -> GraspEvaluator:
    torch.manual_seed(seed)  # weight init only
    return GraspEvaluator(TINY).eval()


def test_scores_are_probabilities_one_per_grasp_and_chunking_does_not_change_them():
    model, g = evaluator(), grasps(7)
    scores = model.score(cloud(), g, generator=torch.Generator().manual_seed(0))
    assert scores.shape == (7,) and bool(((scores > 0) & (scores < 1)).all())
    again = model.score(cloud(), g, generator=torch.Generator().manual_seed(0), chunk=3)
    torch.testing.assert_close(again, scores, rtol=0, atol=1e-6)
    assert model.score(cloud(), g[[]]).shape == (0,)


def test_invariant_to_moving_object_and_grasp_together():
    model, g, c = evaluator(), grasps(6), cloud(64)  # 64 = num_points: no subsampling
    Q = random_rotation(1, generator=torch.Generator().manual_seed(5))[0]
    shift = torch.tensor([0.3, -0.2, 0.1])
    moved_cloud = torch.cat([c[:, :3] @ Q.T + shift, c[:, 3:] @ Q.T], dim=1)
    moved = g.transform(Q, shift)
    torch.testing.assert_close(model.score(moved_cloud, moved), model.score(c, g), rtol=0, atol=2e-5)
    # ... and it is not invariant to moving the grasp alone: it reads the geometry
    assert not torch.allclose(model.score(c, moved), model.score(c, g), atol=1e-4)


def test_differentiable_in_the_grasp():
    model, g = evaluator(), grasps(3)
    t = g.translation.clone().requires_grad_(True)
    c = cloud(64)
    logits = model.logits(c[None, :, :3].expand(3, -1, -1), c[None, :, 3:].expand(3, -1, -1),
                          g.__class__(g.hand, g.rotation, t, g.joints, g.joint_names))
    (grad,) = torch.autograd.grad(logits.sum(), t)
    assert grad.shape == (3, 3) and bool(torch.isfinite(grad).all()) and float(grad.abs().sum()) > 0


def test_save_load_round_trip_and_clear_errors(tmp_path):
    model, g = evaluator(), grasps(4)
    model.save_pretrained(tmp_path / "ev")
    assert is_evaluator(tmp_path / "ev") and not is_evaluator(tmp_path)
    back = GraspEvaluator.from_pretrained(tmp_path / "ev")
    assert back.config == TINY
    torch.testing.assert_close(back.score(cloud(64), g), model.score(cloud(64), g), rtol=0, atol=0)
    config = tmp_path / "ev" / "config.json"
    saved = json.loads(config.read_text())
    config.write_text(json.dumps(saved | {"config": saved["config"] | {"widht": 3}}))
    with pytest.raises(InvalidInputError, match="unknown evaluator config fields"):
        GraspEvaluator.from_pretrained(tmp_path / "ev")
    config.write_text(json.dumps({"method": "geodexgrasp", "config": {}}))
    with pytest.raises(InvalidInputError, match="not a grasp evaluator"):
        GraspEvaluator.from_pretrained(tmp_path / "ev")
    with pytest.raises(InvalidInputError, match="has no config.json"):
        GraspEvaluator.from_pretrained(tmp_path)


@pytest.mark.parametrize("field, value, match", [("num_points", 0, "num_points"), ("depth", "2", "depth"),
                                                 ("dropout", 1.0, "dropout"), ("local_points", 999, "local_points"),
                                                 ("hand", "", "hand")])
def test_bad_configs_are_refused(field, value, match):
    with pytest.raises(InvalidInputError, match=match):
        EvaluatorConfig(**{field: value})


def test_wrong_hand_and_cloud_without_normals_are_refused():
    model = evaluator()
    with pytest.raises(InvalidInputError, match="normals"):
        model.score(cloud()[:, :3], grasps())
    allegro = random_grasps("allegro", "primitives/sphere_r040", 2, 0)
    with pytest.raises(InvalidInputError, match="judges shadow grasps"):
        model.score(cloud(), allegro)


def test_ranking_metrics():
    scores = torch.tensor([0.9, 0.1, 0.8, 0.7, 0.2])
    success = torch.tensor([True, True, False, True, False])
    assert top_k_success(scores, success, 2) == 0.5  # 0.9 passed, 0.8 failed
    assert top_k_success(scores, success, 5) == 0.6
    labels = np.array([1, 0, 1, 0, 1, 0])
    assert auc_within(np.array([3.0, 1, 2, 0, 1, 2]), labels, ["a", "a", "a", "a", "b", "b"]) == pytest.approx(0.5)
    assert np.isnan(auc_within(np.array([1.0, 2]), np.array([1, 1]), ["a", "a"]))  # one class only


def test_training_learns_a_separable_label_and_resumes(tmp_path):
    """Labels that a translation decides (passing grasps sit near the object): the trained
    evaluator ranks them above the failing ones on a held-out object, and a rerun resumes."""
    data = tmp_path / "data"
    build_dataset(data, labels={}, splits=None)
    from equigrasp.data.dataset import save_splits
    from equigrasp.data.shards import Shard, shard_path, write_index, write_shard

    ids = ["primitives/sphere_r040", "primitives/box_x060_y060_z060", "primitives/cylinder_r030_h120"]
    for k, object_id in enumerate(ids):
        g = random_grasps("shadow", object_id, 48, k)
        far = torch.arange(48) % 2 == 0
        g = g.__class__(g.hand, g.rotation, torch.where(far[:, None], g.translation * 0 + 0.5, g.translation * 0.3),
                        g.joints, g.joint_names, object_id=object_id)
        write_shard(shard_path(data, object_id), Shard(g, (~far).numpy(), tuple("x" for _ in range(48))))
    write_index(data, {})
    save_splits(data, {"train": ids[:2], "val": ids[2:]})
    train = TrainConfig(steps=60, batch_size=16, lr=3e-3, checkpoint_every=30, log_every=30)
    model = train_evaluator([data], tmp_path / "run", TINY, train, num_points=96, log=None)
    assert (tmp_path / "run" / "model" / "model.safetensors").is_file()
    from equigrasp.data.dataset import GraspDataset

    val = GraspDataset(data, "val", num_points=96, passed_only=False)
    points, normals = val.clouds.full(ids[2])
    g = val.object_grasps(ids[2])
    scores = model.score(torch.cat([points, normals], dim=1), g)
    assert auc_within(scores.numpy(), val._success.numpy(), [ids[2]] * len(g)) > 0.9
    again = train_evaluator([data], tmp_path / "run", TINY, train, num_points=96, log=None)  # resumes: no steps left
    torch.testing.assert_close(again.score(torch.cat([points, normals], dim=1), g), scores)


def test_training_refuses_data_without_negatives(tmp_path):
    build_dataset(tmp_path, labels={"primitives/sphere_r040": [1, 1, 1, 1]}, splits={"train": ["primitives/sphere_r040"]})
    with pytest.raises(InvalidInputError, match="only passing"):
        train_evaluator([tmp_path], tmp_path / "run", TINY, TrainConfig(steps=1, batch_size=2), log=None)


def test_clean_labels_add_the_penetration_bound():
    from equigrasp.data.shards import Shard

    g = grasps(4)
    g = g.__class__(g.hand, g.rotation, g.translation, g.joints, g.joint_names, object_id="primitives/sphere_r040")
    shard = Shard(g, np.array([True, True, False, True]), ("p",) * 4,
                  {"penetration": np.array([0.001, 0.008, 0.0, 0.005], dtype=np.float32)})
    assert EvaluatorConfig().labels(shard).tolist() == [True, True, False, True]
    assert EvaluatorConfig(max_penetration=0.005).labels(shard).tolist() == [True, False, False, True]
    with pytest.raises(InvalidInputError, match="no penetration metric"):
        EvaluatorConfig(max_penetration=0.005).labels(Shard(g, shard.success, shard.reason))
    with pytest.raises(InvalidInputError, match="max_penetration"):
        EvaluatorConfig(max_penetration=5)

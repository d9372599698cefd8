"""Grasp dataset loader: object splits, cached clouds, items, SIM(3) augmentation, partial views,
collation with worker processes, and the error paths."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import torch

from equigrasp.data import augment as augment_module
from equigrasp.data.augment import Augmentation, stable_seed
from equigrasp.data.dataset import (
    GraspDataset,
    ObjectClouds,
    collate_grasps,
    load_splits,
    make_splits,
    save_splits,
)
from equigrasp.data.shards import Shard, shard_path, write_index, write_shard
from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.geometry.so3 import random_rotation
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand
from equigrasp.objects import load_object

SPHERE, BOX, CYLINDER, TORUS = ("primitives/sphere_r040", "primitives/box_x060_y060_z060",
                                "primitives/cylinder_r030_h120", "primitives/torus_r030_t012")
LABELS = {SPHERE: [1, 0, 1, 1, 0, 1], BOX: [0, 1, 1, 0, 0], CYLINDER: [1, 1, 1, 0], TORUS: [0, 0, 0]}
SPLITS = {"train": [SPHERE, BOX], "val": [CYLINDER], "test": [TORUS]}
N = 256


def random_grasps(hand_name: str, object_id: str, b: int, seed: int) -> Grasp:
    """b grasps with Haar rotations, positions within 15 cm and joints inside the hand's limits."""
    hand = get_hand(hand_name)
    g = torch.Generator().manual_seed(seed)
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    joints = lo + (hi - lo) * torch.rand(b, hand.dof, generator=g)
    return Grasp(hand_name, random_rotation(b, generator=g), 0.15 * (torch.rand(b, 3, generator=g) - 0.5),
                 joints, tuple(hand.joint_names), object_id=object_id)


def write_object(root, object_id: str, labels: list[int], seed: int, hand: str = "shadow") -> None:
    success = np.array(labels, dtype=bool)
    reason = tuple("passed" if s else "push" for s in success)
    write_shard(shard_path(root, object_id),
                Shard(random_grasps(hand, object_id, len(labels), seed), success, reason))


def build_dataset(root, labels: dict[str, list[int]] = LABELS, splits: dict | None = SPLITS) -> None:
    for seed, (object_id, flags) in enumerate(labels.items()):
        write_object(root, object_id, flags, seed)
    write_index(root, {"made_by": "test_data_dataset"})
    if splits is not None:
        save_splits(root, splits)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("grasp_dataset")
    build_dataset(path)
    return path


# ------------------------------------------------------------------------------------- splits
def test_splits_are_deterministic_disjoint_and_complete():
    ids = [f"shapes/{i:03d}" for i in range(40)]
    splits = make_splits(ids, seed=3)
    assert make_splits(list(reversed(ids)) + ids[:5], seed=3) == splits  # order and repeats ignored
    assert {k: len(v) for k, v in splits.items()} == {"train": 24, "val": 6, "test": 10}
    members = [i for v in splits.values() for i in v]
    assert sorted(members) == ids  # each id exactly once
    assert make_splits(ids, seed=4) != splits
    with pytest.raises(InvalidInputError, match="below 1"):
        make_splits(ids, val_fraction=0.5, test_fraction=0.5)


def test_splits_round_trip_and_errors(tmp_path):
    with pytest.raises(InvalidInputError, match="make_splits"):
        load_splits(tmp_path)
    splits = make_splits(["a/1", "a/2", "a/3", "a/4"])
    save_splits(tmp_path, splits)
    assert load_splits(tmp_path) == splits
    with pytest.raises(InvalidInputError, match="disjoint"):
        save_splits(tmp_path, {"train": ["a/1"], "test": ["a/1"]})
    assert load_splits(tmp_path) == splits  # a refused write leaves the file as it was
    (tmp_path / "splits.json").write_text("{not json")
    with pytest.raises(InvalidInputError, match="not valid JSON"):
        load_splits(tmp_path)


# ------------------------------------------------------------------------------------- items
def test_passed_only_and_split_filtering(root):
    every = GraspDataset(root, None, num_points=N, passed_only=False, center=False)
    assert len(every) == sum(map(len, LABELS.values()))
    assert every.grasps_per_object() == {k: len(v) for k, v in LABELS.items()}
    labels = torch.stack([every[i]["success"] for i in range(len(every))])
    assert int(labels.sum()) == sum(map(sum, LABELS.values()))
    passed = GraspDataset(root, None, num_points=N)
    assert len(passed) == sum(map(sum, LABELS.values()))
    assert all(bool(passed[i]["success"]) for i in range(len(passed)))
    assert passed.grasps_per_object() == {k: sum(v) for k, v in LABELS.items()}
    train = GraspDataset(root, "train", num_points=N)
    assert train.object_ids == (BOX, SPHERE) and len(train) == sum(LABELS[SPHERE]) + sum(LABELS[BOX])
    assert {train[i]["object_id"] for i in range(len(train))} == {BOX, SPHERE}
    # item grasps are the stored passing grasps (object frame without centring)
    stored = Grasp.load(shard_path(root, SPHERE))
    keep = [i for i, s in enumerate(LABELS[SPHERE]) if s]
    plain = GraspDataset(root, "train", num_points=N, center=False)
    torch.testing.assert_close(plain.object_grasps(SPHERE).translation, stored.translation[keep])
    assert (plain.hand, len(plain.joint_names)) == ("shadow", 24)


def test_grasp_fraction_keeps_nested_subsets_per_object(root):
    full = GraspDataset(root, None, num_points=N, passed_only=False)
    half = GraspDataset(root, None, num_points=N, passed_only=False, grasp_fraction=0.5)
    quarter = GraspDataset(root, None, num_points=N, passed_only=False, grasp_fraction=0.25)
    for object_id, count in full.grasps_per_object().items():
        assert half.grasps_per_object()[object_id] == math.ceil(count / 2)
        assert quarter.grasps_per_object()[object_id] == max(1, math.ceil(count / 4))
        rows = {tuple(t.tolist()) for t in half.object_grasps(object_id).translation}
        assert {tuple(t.tolist()) for t in quarter.object_grasps(object_id).translation} <= rows
    for bad in (0, 1.5, -0.1):
        with pytest.raises(InvalidInputError, match="grasp_fraction"):
            GraspDataset(root, None, num_points=N, grasp_fraction=bad)


def test_item_shapes_dtypes_and_surface(root):
    ds = GraspDataset(root, None, num_points=N, center=False)
    for i in (0, len(ds) - 1):
        item = ds[i]
        assert item["points"].shape == item["normals"].shape == (N, 3)
        assert item["points"].dtype == item["normals"].dtype == torch.float32
        assert isinstance(item["grasp"], Grasp) and len(item["grasp"]) == 1
        assert item["grasp"].rotation.dtype == torch.float32 and item["grasp"].object_id == item["object_id"]
        assert item["success"].dtype == torch.bool and item["success"].shape == ()
        obj = load_object(item["object_id"])
        torch.testing.assert_close(item["normals"].norm(dim=-1), torch.ones(N), atol=1e-5, rtol=0)
        assert obj.signed_distance(item["points"].double()).abs().max() < 1e-4
        _, exact = obj.closest_points(item["points"].double())
        assert (exact.float() * item["normals"]).sum(-1).min() > 0.999  # outward face normals


def test_centring_moves_cloud_and_grasp_together(root):
    plain = GraspDataset(root, "train", num_points=N, center=False)
    centred = GraspDataset(root, "train", num_points=N)
    for i in range(len(plain)):
        a, b = plain[i], centred[i]
        assert b["points"].double().mean(0).abs().max() < 1e-5
        shift = b["transform"]["translation"]
        torch.testing.assert_close(shift, -a["points"].double().mean(0).float(), atol=1e-6, rtol=0)
        torch.testing.assert_close(b["points"], a["points"] + shift, atol=1e-6, rtol=0)
        torch.testing.assert_close(b["grasp"].translation, a["grasp"].translation + shift, atol=1e-6, rtol=0)
        torch.testing.assert_close(b["grasp"].rotation, a["grasp"].rotation)


def test_augmentation_is_one_similarity_of_cloud_normals_and_grasp(root):
    plain = GraspDataset(root, None, num_points=N, center=False)
    aug = GraspDataset(root, None, num_points=N, augment=Augmentation(scale_range=(0.5, 2.0)))
    rotations = []
    for i in range(len(plain)):
        a, b = plain[i], aug[i]
        R, t, s = (b["transform"][k] for k in ("rotation", "translation", "scale"))
        rotations.append(R)
        torch.testing.assert_close(R.T @ R, torch.eye(3), atol=1e-6, rtol=0)
        assert torch.det(R) > 0 and 0.5 <= float(s) <= 2.0
        torch.testing.assert_close(b["points"], s * a["points"] @ R.T + t, atol=1e-5, rtol=0)
        torch.testing.assert_close(b["normals"], a["normals"] @ R.T, atol=1e-5, rtol=0)
        torch.testing.assert_close(b["normals"].norm(dim=-1), torch.ones(N), atol=1e-5, rtol=0)
        expected = a["grasp"].transform(R, t, s)
        torch.testing.assert_close(b["grasp"].rotation, expected.rotation, atol=1e-5, rtol=0)
        torch.testing.assert_close(b["grasp"].translation, expected.translation, atol=1e-5, rtol=0)
        torch.testing.assert_close(b["grasp"].joints, a["grasp"].joints, atol=0, rtol=0)
        # independent of the reported transform: hand-to-cloud distances scale by s, the
        # cloud's frame seen from the hand does not turn
        d_a = (a["points"] - a["grasp"].translation).norm(dim=-1)
        d_b = (b["points"] - b["grasp"].translation).norm(dim=-1)
        torch.testing.assert_close(d_b, s * d_a, atol=1e-5, rtol=0)
        local_a = (a["points"] - a["grasp"].translation) @ a["grasp"].rotation[0]
        local_b = (b["points"] - b["grasp"].translation) @ b["grasp"].rotation[0]
        torch.testing.assert_close(local_b, s * local_a, atol=1e-5, rtol=0)
    spread = torch.stack(rotations).mean(0).abs().max()  # Haar draws average towards 0
    assert spread < 0.6 and not torch.allclose(rotations[0], rotations[1])


def test_jitter_moves_points_only(root):
    base = GraspDataset(root, None, num_points=N, augment=Augmentation())
    noisy = GraspDataset(root, None, num_points=N, augment=Augmentation(jitter_std=2e-3))
    a, b = base[1], noisy[1]
    torch.testing.assert_close(b["transform"]["rotation"], a["transform"]["rotation"])
    torch.testing.assert_close(b["normals"], a["normals"])
    torch.testing.assert_close(b["grasp"].translation, a["grasp"].translation)
    assert (b["points"] - a["points"]).std().item() == pytest.approx(2e-3, rel=0.1)


def test_partial_views_see_only_the_visible_surface(root):
    radius = 0.04
    for n in (128, 4096):  # farthest-point subsampling, and padding by resampling (views hold ~2.5k)
        ds = GraspDataset(root, "train", num_points=n, partial_view=True, center=False)
        sphere_items = [i for i in range(len(ds)) if ds[i]["object_id"] == SPHERE][:2]
        views = []
        for i in sphere_items:
            item = ds[i]
            points, normals, eye = item["points"].double(), item["normals"].double(), item["viewpoint"].double()
            assert points.shape == (n, 3)
            obj = load_object(SPHERE)
            assert obj.signed_distance(points).abs().max() < 2e-3
            torch.testing.assert_close(normals.norm(dim=-1), torch.ones(n, dtype=torch.float64), atol=1e-5, rtol=0)
            assert ((eye - points) * normals).sum(-1).min() > -1e-6  # faces the camera
            assert (points @ eye).min() > radius**2 * 0.98  # inside the cap a camera at eye can see
            views.append(eye)
        assert not torch.allclose(views[0], views[1])
    box = GraspDataset(root, "train", num_points=512, partial_view=True, center=False)
    item = next(box[i] for i in range(len(box)) if box[i]["object_id"] == BOX)
    _, exact = load_object(BOX).closest_points(item["points"].double())
    torch.testing.assert_close(item["normals"].double(), exact, atol=1e-6, rtol=0)


def test_partial_views_follow_the_augmentation(root):
    plain = GraspDataset(root, "val", num_points=N, partial_view=True, center=False)
    aug = GraspDataset(root, "val", num_points=N, partial_view=True, augment=Augmentation(scale_range=(0.8, 1.2)))
    a, b = plain[0], aug[0]
    R, t, s = (b["transform"][k] for k in ("rotation", "translation", "scale"))
    torch.testing.assert_close(b["points"], s * a["points"] @ R.T + t, atol=1e-5, rtol=0)
    torch.testing.assert_close(b["viewpoint"], s * a["viewpoint"] @ R.T + t, atol=1e-5, rtol=0)
    assert b["points"].double().mean(0).abs().max() < 1e-5


def test_items_are_reproducible_and_change_with_the_epoch(root):
    ds = GraspDataset(root, None, num_points=N, augment=Augmentation(jitter_std=1e-3))
    again = GraspDataset(root, None, num_points=N, augment=Augmentation(jitter_std=1e-3))
    first = ds[2]
    torch.testing.assert_close(again[2]["points"], first["points"], atol=0, rtol=0)
    torch.testing.assert_close(ds[2]["grasp"].rotation, first["grasp"].rotation, atol=0, rtol=0)
    assert not torch.allclose(ds[3]["transform"]["rotation"], first["transform"]["rotation"])
    ds.set_epoch(1)
    assert not torch.allclose(ds[2]["points"], first["points"], atol=1e-3)
    ds.set_epoch(0)
    torch.testing.assert_close(ds[2]["points"], first["points"], atol=0, rtol=0)
    other_seed = GraspDataset(root, None, num_points=N, seed=1)
    assert not torch.allclose(other_seed[2]["points"], GraspDataset(root, None, num_points=N)[2]["points"])


# ------------------------------------------------------------------------------------- cache
def test_seeds_are_stable_across_processes():
    # golden values: they must not depend on PYTHONHASHSEED; regenerate only if the scheme changes
    assert stable_seed(0, SPHERE) == 7821285722954587270
    assert stable_seed(7, 3, 11) == 17205951393823839645


def test_cloud_cache_round_trip_and_corrupt_file_recovery(tmp_path):
    clouds = ObjectClouds(tmp_path, 64, seed=3)
    points, normals = clouds.full(SPHERE)
    path = clouds.cache_path(SPHERE)
    assert path == tmp_path / "clouds" / "primitives_sphere_r040_64_3.npz" and path.is_file()

    def no_mesh(object_id):
        raise AssertionError("the cached cloud should have been read from disk")

    cached = ObjectClouds(tmp_path, 64, seed=3, loader=no_mesh).full(SPHERE)
    torch.testing.assert_close(cached[0], points, atol=0, rtol=0)
    torch.testing.assert_close(cached[1], normals, atol=0, rtol=0)
    assert not torch.allclose(ObjectClouds(None, 64, seed=4).full(SPHERE)[0], points)
    for damage in (b"not a zip file", path.read_bytes()[:100]):
        path.write_bytes(damage)
        rebuilt = ObjectClouds(tmp_path, 64, seed=3).full(SPHERE)
        torch.testing.assert_close(rebuilt[0], points, atol=0, rtol=0)
        with np.load(path, allow_pickle=False) as data:  # rewritten whole
            np.testing.assert_array_equal(data["points"], points.numpy())
    np.savez(path.open("wb"), points=np.zeros((3, 3), np.float32), normals=np.zeros((3, 3), np.float32),
             object_id=np.array(SPHERE))  # wrong shape
    torch.testing.assert_close(ObjectClouds(tmp_path, 64, seed=3).full(SPHERE)[0], points, atol=0, rtol=0)


def test_reading_a_dataset_writes_nothing_into_its_folder(root, tmp_path, monkeypatch):
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    monkeypatch.setenv("EQUIGRASP_CACHE", str(tmp_path / "user-cache"))
    GraspDataset(root, None, num_points=24)  # the default: the user cache
    GraspDataset(root, None, num_points=25, cache_dir=tmp_path / "given")
    GraspDataset(root, None, num_points=26, cache_dir=None)  # memory only
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before
    assert len(list((tmp_path / "user-cache" / "clouds").glob("*_24_0.npz"))) >= 1
    assert len(list((tmp_path / "given" / "clouds").glob("*_25_0.npz"))) >= 1
    assert not list(tmp_path.rglob("*_26_0.npz"))


# ------------------------------------------------------------------------------------- batching
def test_collate_and_dataloader_with_workers(root):
    ds = GraspDataset(root, None, num_points=N, augment=Augmentation())
    batch = collate_grasps([ds[0], ds[1], ds[2]])
    assert batch["points"].shape == batch["normals"].shape == (3, N, 3)
    assert batch["success"].shape == (3,) and batch["success"].dtype == torch.bool
    assert len(batch["grasp"]) == 3 and len(batch["object_id"]) == 3
    assert batch["transform"]["rotation"].shape == (3, 3, 3) and batch["transform"]["scale"].shape == (3,)
    start = time.perf_counter()
    loader = torch.utils.data.DataLoader(ds, batch_size=4, num_workers=2, collate_fn=collate_grasps)
    batches = list(loader)
    assert time.perf_counter() - start < 20
    assert sum(len(b["grasp"]) for b in batches) == len(ds)
    serial = [collate_grasps([ds[i] for i in range(j, min(j + 4, len(ds)))]) for j in range(0, len(ds), 4)]
    for got, want in zip(batches, serial):
        torch.testing.assert_close(got["points"], want["points"], atol=0, rtol=0)
        torch.testing.assert_close(got["grasp"].translation, want["grasp"].translation, atol=0, rtol=0)
        assert got["object_id"] == want["object_id"]
    ds.set_epoch(1)  # workers start from the dataset as it is when the loader is iterated
    first = next(iter(loader))
    torch.testing.assert_close(first["points"], collate_grasps([ds[i] for i in range(4)])["points"], atol=0, rtol=0)
    assert not torch.allclose(first["points"], batches[0]["points"])


# ------------------------------------------------------------------------------------- errors
def test_errors_say_what_is_wrong(root, tmp_path):
    with pytest.raises(InvalidInputError, match="not an equigrasp dataset"):
        GraspDataset(tmp_path, None)
    with pytest.raises(UnknownNameError, match="train, val, test"):
        GraspDataset(root, "holdout")
    with pytest.raises(InvalidInputError, match="no passing grasps in split 'test'.*passed_only=False"):
        GraspDataset(root, "test", num_points=N)
    assert len(GraspDataset(root, "test", num_points=N, passed_only=False)) == len(LABELS[TORUS])
    with pytest.raises(InvalidInputError, match="num_points"):
        GraspDataset(root, None, num_points=0)
    with pytest.raises(InvalidInputError, match="scale_range"):
        Augmentation(scale_range=(2.0, 1.0))
    with pytest.raises(InvalidInputError, match="jitter_std"):
        Augmentation(jitter_std=-1.0)
    with pytest.raises(UnknownNameError, match="not in this dataset"):
        GraspDataset(root, "train", num_points=N).object_grasps(TORUS)


def test_missing_splits_file_and_mixed_hands_are_refused(tmp_path):
    build_dataset(tmp_path, {SPHERE: [1, 1]}, splits=None)
    with pytest.raises(InvalidInputError, match="make_splits"):
        GraspDataset(tmp_path, "train")
    write_object(tmp_path, BOX, [1, 0], seed=9, hand="panda")
    write_index(tmp_path)
    with pytest.raises(InvalidInputError, match="mixes shards of different hands.*panda"):
        GraspDataset(tmp_path, None, num_points=N)


def test_a_view_that_sees_nothing_is_retried_then_reported(root, monkeypatch):
    calls = []

    def blind(obj, camera, **kwargs):
        calls.append(camera.position)
        return torch.zeros(camera.height, camera.width)

    monkeypatch.setattr(augment_module, "render_depth", blind)
    ds = GraspDataset(root, "train", num_points=N, partial_view=True)
    with pytest.raises(InvalidInputError, match="none of 8 random views"):
        ds[0]
    assert len(calls) == 8 and not np.allclose(calls[0], calls[1])


def test_a_label_function_decides_what_counts_as_success(root):
    flipped = GraspDataset(root, "train", num_points=N, passed_only=False, label=lambda shard: ~shard.success)
    plain = GraspDataset(root, "train", num_points=N, passed_only=False)
    assert torch.equal(flipped._success, ~plain._success)
    kept = GraspDataset(root, "train", num_points=N, label=lambda shard: ~shard.success)  # passed_only follows it
    assert len(kept) == int((~plain._success).sum()) and bool(kept._success.all())
    with pytest.raises(InvalidInputError, match="one bool per grasp"):
        GraspDataset(root, "train", num_points=N, label=lambda shard: shard.success[:1])


def test_a_nested_training_subset_is_a_split_to_train_on(tmp_path):
    from equigrasp.data.splits import save_subsets

    build_dataset(tmp_path)
    save_subsets(tmp_path, [SPHERE, BOX], {"train_1": [SPHERE], "train_2": [SPHERE, BOX]}, seed=0)
    subset = GraspDataset(tmp_path, "train_1", num_points=N)
    assert subset.object_ids == (SPHERE,) and len(subset) == sum(LABELS[SPHERE])
    assert set(GraspDataset(tmp_path, "train_2", num_points=N).object_ids) == {BOX, SPHERE}
    with pytest.raises(UnknownNameError, match="it holds: train, val, test, train_1, train_2"):
        GraspDataset(tmp_path, "train_3", num_points=N)

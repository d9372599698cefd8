"""Training data from a grasp dataset folder: object splits, cached clouds, a torch Dataset.

>>> splits = make_splits(list(load_index("data/shadow")["objects"]))
>>> save_splits("data/shadow", splits)
>>> ds = GraspDataset("data/shadow", "train", num_points=1024, augment=Augmentation())
>>> loader = torch.utils.data.DataLoader(ds, batch_size=32, shuffle=True, collate_fn=collate_grasps)

Files (besides the shards, :mod:`equigrasp.data.shards`)::

    DIR/splits.json                        {"format": "equigrasp-splits", "version": 1,
                                            "splits": {"train": [ids], "val": [...], "test": [...]}}
    CACHE/clouds/<stem>_<N>_<seed>.npz     cached surface cloud: points, normals (N, 3) float32,
                                           object_id (a string array); rebuilt if unreadable

``CACHE`` is :func:`~equigrasp.objects.cache_dir` (``$EQUIGRASP_CACHE``, else
``$XDG_CACHE_HOME/equigrasp``, else ``~/.cache/equigrasp``) or the ``cache_dir`` a caller gives:
reading a dataset never writes into its folder.

An item is one grasp with its object's cloud, in the *item frame* ``p_item = s R p_object + t``
(centring and :class:`~equigrasp.data.augment.Augmentation`); the applied transform is part of
the item. Items draw from :func:`~equigrasp.data.augment.item_generator` ``(seed, epoch, index)``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import warnings
import zipfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np
import torch

from equigrasp._io import atomic_write, read_document
from equigrasp.data.augment import (
    Augmentation,
    item_generator,
    partial_view,
    stable_seed,
)
from equigrasp.data.shards import Shard, load_index, read_shard, shard_stem
from equigrasp.errors import InvalidInputError, UnknownNameError, require, require_int
from equigrasp.grasp import Grasp
from equigrasp.objects import ObjectModel, load_object
from equigrasp.objects import cache_dir as user_cache_dir

_USER_CACHE = object()  # GraspDataset's default cache_dir: the user cache, not the dataset folder
SPLITS_FORMAT = "equigrasp-splits"
SPLITS_VERSION = 1
SPLIT_NAMES = ("train", "val", "test")

__all__ = ["Augmentation", "GraspDataset", "ObjectClouds", "collate_grasps", "load_splits",
           "make_splits", "save_splits"]


# ------------------------------------------------------------------------------------- splits
def make_splits(object_ids: Iterable[str], *, val_fraction: float = 0.15, test_fraction: float = 0.25,
                seed: int = 0) -> dict[str, list[str]]:
    """Split objects (not grasps) into ``train`` / ``val`` / ``test``, each list sorted.

    Deterministic in the *set* of ids and ``seed``: ids are de-duplicated and sorted, then
    permuted by ``numpy.random.default_rng(seed)``; ``round(fraction * n)`` go to test, then
    val, the rest to train. Every id lands in exactly one split."""
    ids = sorted(set(object_ids))
    require(all(isinstance(i, str) for i in ids), "object ids must be strings")
    require(0 <= val_fraction and 0 <= test_fraction and val_fraction + test_fraction < 1,
            f"need val_fraction, test_fraction >= 0 with a sum below 1, got {val_fraction}, {test_fraction}")
    stable_seed(seed)  # validates: a non-negative integer
    order = [ids[i] for i in np.random.default_rng(seed).permutation(len(ids))]
    n_test = round(test_fraction * len(ids))
    n_val = min(round(val_fraction * len(ids)), len(ids) - n_test)
    return {"train": sorted(order[n_test + n_val:]), "val": sorted(order[n_test:n_test + n_val]),
            "test": sorted(order[:n_test])}


def save_splits(root: str | os.PathLike, splits: dict[str, Sequence[str]]) -> Path:
    """Write ``splits`` (name -> object ids, disjoint) atomically to ``root/splits.json``."""
    require(isinstance(splits, dict) and splits, "splits must be a non-empty dict name -> list of object ids")
    owner: dict[str, str] = {}
    for name, ids in splits.items():
        require(isinstance(name, str) and not isinstance(ids, str) and all(isinstance(i, str) for i in ids),
                f"split {name!r} must be a list of object id strings")
        for object_id in ids:
            require(object_id not in owner or owner[object_id] == name,
                    f"object {object_id!r} is in splits {owner.get(object_id)!r} and {name!r}; "
                    "splits must be disjoint (make them with make_splits)")
            owner[object_id] = name
    path = Path(root) / "splits.json"
    names = [n for n in SPLIT_NAMES if n in splits] + sorted(set(splits) - set(SPLIT_NAMES))
    doc = {"format": SPLITS_FORMAT, "version": SPLITS_VERSION,
           "splits": {name: sorted(set(splits[name])) for name in names}}
    with atomic_write(path, "w") as f:
        json.dump(doc, f, indent=1)
    return path


def load_splits(root: str | os.PathLike) -> dict[str, list[str]]:
    """Read ``root/splits.json`` written by :func:`save_splits` (name -> object ids)."""
    fix = "; rewrite it with save_splits"
    doc = read_document(Path(root) / "splits.json", SPLITS_FORMAT, SPLITS_VERSION, kind="splits file", fix=fix,
                        missing=f"this dataset has no object splits yet; make them with "
                                f"save_splits({str(root)!r}, make_splits(load_index({str(root)!r})['objects'])) "
                                "(equigrasp.data.dataset), or pass split=None to use every object")
    require(isinstance(doc.get("splits"), dict),
            f"{Path(root) / 'splits.json'} is not an equigrasp splits file (format {SPLITS_FORMAT!r}){fix}")
    return {str(name): [str(i) for i in ids] for name, ids in doc["splits"].items()}


def named_splits(root: str | os.PathLike) -> dict[str, list[str]]:
    """Every named group of object ids of the folder: the splits of ``root/splits.json``, then
    the nested training subsets of ``root/subsets.json`` where it has one (``train_38``;
    :mod:`equigrasp.data.splits`)."""
    groups = dict(load_splits(root))
    if (Path(root) / "subsets.json").is_file():
        from equigrasp.data.splits import load_subsets

        groups |= load_subsets(root)
    return groups


def split_objects(root: str | os.PathLike, split: str) -> list[str]:
    """Object ids of ``split``, a split or a nested training subset (:func:`named_splits`);
    UnknownNameError lists both."""
    splits = load_splits(root)
    if split in splits:  # subsets.json is read only for a name that is not a split
        return splits[split]
    groups = named_splits(root)
    if split not in groups:
        raise UnknownNameError(f"unknown split {split!r} in {Path(root) / 'splits.json'}; it holds: "
                               f"{', '.join(groups)} (or pass split=None for every object)")
    return groups[split]


# ------------------------------------------------------------------------------------- clouds
class ObjectClouds:
    """Per-object surface clouds, cached in memory and (with ``root``) on disk.

    ``full(id)`` is a fixed cloud per ``(object_id, num_points, seed)``: area-uniform surface
    samples with outward unit face normals, drawn from a generator seeded by
    :func:`~equigrasp.data.augment.stable_seed` ``(seed, object_id)``. ``partial(id, generator)``
    is a fresh random depth-camera view (see :func:`~equigrasp.data.augment.partial_view`).

    Args:
        cache: cache folder; clouds go to ``cache/clouds/<stem>_<N>_<seed>.npz``; None: memory
            only. Never a dataset folder (:class:`GraspDataset` passes the user cache).
        num_points: N >= 1. seed: >= 0.
        loader: object id -> ObjectModel (default the built-in sets). The cache key does not see
            the mesh: give a loader that returns other meshes for built-in ids its own ``cache``.
    """

    def __init__(self, cache: str | os.PathLike | None, num_points: int, *, seed: int = 0,
                 loader: Callable[[str], ObjectModel] = load_object) -> None:
        require_int(num_points, "num_points")
        stable_seed(seed)  # validates
        self.root = None if cache is None else Path(cache)
        self.num_points, self.seed, self._loader = num_points, seed, loader
        self._objects: dict[str, ObjectModel] = {}
        self._full: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    def object(self, object_id: str) -> ObjectModel:
        """The (memory-cached) object model."""
        if object_id not in self._objects:
            self._objects[object_id] = self._loader(object_id)
        return self._objects[object_id]

    def cache_path(self, object_id: str) -> Path | None:
        """Where the full cloud of ``object_id`` is cached on disk (None without a root)."""
        if self.root is None:
            return None
        return self.root / "clouds" / f"{shard_stem(object_id)}_{self.num_points}_{self.seed}.npz"

    def full(self, object_id: str) -> tuple[torch.Tensor, torch.Tensor]:
        """``points, normals`` (N, 3) float32 in the object frame; normals unit and outward."""
        if object_id not in self._full:
            cloud = self._read_cache(object_id)
            if cloud is None:
                generator = torch.Generator().manual_seed(stable_seed(self.seed, object_id))
                points, normals = self.object(object_id).sample_surface(self.num_points, generator=generator)
                cloud = (points.float(), torch.nn.functional.normalize(normals.double(), dim=-1).float())
                self._write_cache(object_id, cloud)
            self._full[object_id] = cloud
        return self._full[object_id]

    def partial(self, object_id: str, generator: torch.Generator) -> tuple[torch.Tensor, ...]:
        """``points, normals`` (N, 3) float32 of a random view and the camera position (3,),
        all in the object frame."""
        return partial_view(self.object(object_id), self.num_points, generator)

    def _read_cache(self, object_id: str) -> tuple[torch.Tensor, torch.Tensor] | None:
        path = self.cache_path(object_id)
        if path is None or not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                points, normals, stored_id = data["points"], data["normals"], str(data["object_id"])
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None  # torn or foreign file: rebuilt and overwritten
        shape = (self.num_points, 3)
        ok = (stored_id == object_id and points.shape == shape and normals.shape == shape
              and points.dtype == normals.dtype == np.float32 and np.isfinite(points).all()
              and np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-4))
        return (torch.from_numpy(points), torch.from_numpy(normals)) if ok else None

    def _write_cache(self, object_id: str, cloud: tuple[torch.Tensor, torch.Tensor]) -> None:
        path = self.cache_path(object_id)
        if path is None:
            return
        try:
            with atomic_write(path, "wb") as f:
                np.savez(f, points=cloud[0].numpy(), normals=cloud[1].numpy(), object_id=np.array(object_id))
        except OSError as exc:  # read-only dataset folder: keep the cloud in memory only
            warnings.warn(f"could not cache the cloud of {object_id!r} at {path}: {exc}", stacklevel=3)


# ------------------------------------------------------------------------------------- dataset
class GraspDataset(torch.utils.data.Dataset):
    """One item per grasp of a dataset folder (``DIR/index.json`` + shards), for training.

    Args:
        root: dataset folder. split: a name in ``root/splits.json``, or None for every object.
        num_points: N points per cloud. passed_only: only grasps that passed the judge (else all
            the shards keep, with their labels: a thinned shard keeps K failing ones).
        augment: random SIM(3) + jitter, or None.
        partial_view: clouds from a random depth-camera view per item (item key ``viewpoint``:
            the camera position, item frame) instead of the fixed full surface cloud.
        center: translate so that the item's cloud centroid (of the N points returned, i.e. of
            the visible part for partial views) is the origin.
        seed: seeds the clouds and the per-item randomness.
        grasp_fraction: keep this fraction of each object's grasps (at least one where it has
            any): a fixed random subset per object, nested (a smaller fraction keeps a subset of
            a larger one's). For data-efficiency studies.
        object_loader: object id -> ObjectModel (default: the built-in object sets).
        cache_dir: where object clouds are cached (default :func:`~equigrasp.objects.cache_dir`;
            None: memory only). Reading a dataset never writes into its folder.
        label: what counts as success: a function of a :class:`~equigrasp.data.shards.Shard`
            returning its (B,) bool labels (None: ``shard.success``, the judge's verdict);
            ``passed_only`` keeps the grasps it labels True. E.g. a verdict with a penetration
            bound, or another judge's ``judge_<preset>`` metric.

    Items (``__getitem__``): ``points`` (N, 3) float32 and ``normals`` (N, 3) float32 unit, item
    frame; ``grasp``: a Grasp of batch 1 (float32, item frame); ``success``: bool tensor ();
    ``object_id``: str; ``transform``: ``rotation`` (3, 3), ``translation`` (3,), ``scale`` ()
    float32 with ``p_item = scale * rotation @ p_object + translation`` (before jitter) and
    ``grasp = stored.transform(rotation, translation, scale)``. The shards are read once here.
    """

    def __init__(self, root: str | os.PathLike, split: str | None = "train", *, num_points: int = 1024,
                 passed_only: bool = True, augment: Augmentation | None = None, partial_view: bool = False,
                 center: bool = True, seed: int = 0, grasp_fraction: float = 1.0,
                 object_loader: Callable[[str], ObjectModel] = load_object,
                 cache_dir: str | os.PathLike | None | object = _USER_CACHE,
                 label: Callable[[Shard], np.ndarray] | None = None) -> None:
        self.root = Path(root)
        require(isinstance(grasp_fraction, (int, float)) and 0 < grasp_fraction <= 1,
                f"grasp_fraction must be in (0, 1], got {grasp_fraction!r}")
        self.grasp_fraction = float(grasp_fraction)
        index = load_index(self.root)
        cache = user_cache_dir() if cache_dir is _USER_CACHE else cache_dir
        self.clouds = ObjectClouds(cache, num_points, seed=seed, loader=object_loader)
        require(augment is None or isinstance(augment, Augmentation),
                f"augment must be an Augmentation or None, got {type(augment).__name__}")
        self.split, self.passed_only, self.augment, self.label = split, passed_only, augment, label
        self.partial_view, self.center, self.seed, self.epoch = partial_view, center, seed, 0
        wanted = sorted(index["objects"]) if split is None else split_objects(self.root, split)
        present = [i for i in wanted if i in index["objects"]]
        grasps, success, owner = self._read(index, present)
        label = "every object" if split is None else f"split {split!r}"
        require(len(success) > 0,
                f"no {'passing ' if passed_only else ''}grasps in {label} of {self.root} "
                f"({len(present)} of its {len(wanted)} objects have shards)"
                + ("; try passed_only=False or another split" if passed_only else "; choose another split"))
        self._grasps, self._success, self._owner = grasps, success, owner
        self.object_ids: tuple[str, ...] = tuple(present)
        self.hand, self.joint_names = grasps.hand, grasps.joint_names
        for object_id in self.object_ids:
            self.clouds.full(object_id)  # build or read every cache now, not in each worker

    def _read(self, index: dict, object_ids: list[str]) -> tuple[Grasp | None, torch.Tensor, torch.Tensor]:
        parts, labels, owner, hands = [], [], [], {}
        for k, object_id in enumerate(object_ids):
            shard = read_shard(self.root / index["objects"][object_id]["file"])
            hands.setdefault((shard.grasp.hand, shard.grasp.joint_names), object_id)
            success = shard.success if self.label is None else np.asarray(self.label(shard), dtype=bool)
            require(success.shape == shard.success.shape,
                    f"label must return one bool per grasp ({shard.success.shape}), got {success.shape} for {object_id}")
            keep = np.flatnonzero(success) if self.passed_only else np.arange(len(shard.grasp))
            if self.grasp_fraction < 1 and len(keep):
                order = np.random.default_rng(stable_seed(self.seed, object_id)).permutation(len(keep))
                keep = np.sort(keep[order[:max(1, math.ceil(self.grasp_fraction * len(keep)))]])
            if len(keep):
                parts.append(shard.grasp[keep.tolist()].to(torch.float32))
                labels.append(torch.from_numpy(success[keep]))
                owner.append(torch.full((len(keep),), k, dtype=torch.long))
        if len(hands) > 1:
            found = ", ".join(f"{hand} (e.g. {obj})" for (hand, _), obj in hands.items())
            raise InvalidInputError(f"{self.root} mixes shards of different hands or joint sets: {found}; "
                                    "keep one hand per dataset folder")
        if not parts:
            return None, torch.zeros(0, dtype=torch.bool), torch.zeros(0, dtype=torch.long)
        return Grasp.cat(parts), torch.cat(labels), torch.cat(owner)

    # ---------------------------------------------------------------------------- bookkeeping
    def __len__(self) -> int:
        return len(self._success)

    def set_epoch(self, epoch: int) -> None:
        """Use the randomness of ``epoch`` from now on (call before each epoch; DataLoader
        workers see it when they start, so not with ``persistent_workers=True``)."""
        stable_seed(epoch)  # validates
        self.epoch = int(epoch)

    def grasps_per_object(self) -> dict[str, int]:
        """{object id: number of items} for every object of the split that has a shard (0 where
        ``passed_only`` left none of its grasps)."""
        counts = torch.bincount(self._owner, minlength=len(self.object_ids)).tolist()
        return dict(zip(self.object_ids, counts))

    def object_grasps(self, object_id: str) -> Grasp:
        """All item grasps of ``object_id`` in the object frame (no centring or augmentation)."""
        if object_id not in self.object_ids:
            raise UnknownNameError(f"object {object_id!r} is not in this dataset; "
                                   f"objects: {', '.join(self.object_ids)}")
        rows = torch.nonzero(self._owner == self.object_ids.index(object_id))[:, 0]
        return _with_object(self._grasps[rows], object_id)

    # ---------------------------------------------------------------------------- items
    def __getitem__(self, index: int) -> dict:
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(f"item {index} out of range for a dataset of {len(self)} grasps")
        generator = item_generator(self.seed, self.epoch, index)
        object_id = self.object_ids[int(self._owner[index])]
        viewpoint = None
        if self.partial_view:
            points, normals, viewpoint = self.clouds.partial(object_id, generator)
        else:
            points, normals = self.clouds.full(object_id)
        rotation, scale = (torch.eye(3, dtype=torch.float64), 1.0) if self.augment is None \
            else self.augment.sample(generator)
        centre = points.double().mean(0) if self.center else torch.zeros(3, dtype=torch.float64)
        translation = -scale * rotation @ centre  # p_item = s R (p - c) = s R p + t
        item_points = (scale * points.double() @ rotation.T + translation).float()
        if self.augment is not None:
            item_points = self.augment.jitter(item_points, generator)
        grasp = _with_object(self._grasps[index].to(torch.float64).transform(rotation, translation, scale),
                             object_id).to(torch.float32)
        item = {"points": item_points, "normals": (normals.double() @ rotation.T).float(), "grasp": grasp,
                "success": self._success[index].clone(), "object_id": object_id,
                "transform": {"rotation": rotation.float(), "translation": translation.float(),
                              "scale": torch.tensor(scale, dtype=torch.float32)}}
        if viewpoint is not None:
            item["viewpoint"] = (scale * viewpoint.double() @ rotation.T + translation).float()
        return item


def _with_object(grasp: Grasp, object_id: str) -> Grasp:
    return dataclasses.replace(grasp, object_id=object_id)


def collate_grasps(items: Sequence[dict]) -> dict:
    """Batch items of :class:`GraspDataset` (``DataLoader(collate_fn=collate_grasps)``).

    Returns ``points``, ``normals`` (B, N, 3); ``grasp``: one Grasp of B (``Grasp.cat``);
    ``success`` (B,) bool; ``object_id``: list of B str; ``transform`` with ``rotation`` (B, 3, 3),
    ``translation`` (B, 3), ``scale`` (B,); and ``viewpoint`` (B, 3) where the items have it."""
    require(len(items) > 0, "collate_grasps needs at least one item")
    batch = {"points": torch.stack([it["points"] for it in items]),
             "normals": torch.stack([it["normals"] for it in items]),
             "grasp": Grasp.cat([it["grasp"] for it in items]),
             "success": torch.stack([it["success"] for it in items]),
             "object_id": [it["object_id"] for it in items],
             "transform": {k: torch.stack([it["transform"][k] for it in items])
                           for k in ("rotation", "translation", "scale")}}
    if all("viewpoint" in it for it in items):
        batch["viewpoint"] = torch.stack([it["viewpoint"] for it in items])
    return batch

"""Training GeoDexGrasp: disentangled encoder pre-training, then stage 2, stage 3, joint tuning.

``equigrasp pretrain`` and ``equigrasp train geodexgrasp`` (:func:`train_command`, the method
registry's train entry; the coupled baseline's too) call these. Both run on
:func:`equigrasp.methods.training.fit`, so both are resumable, logged and DDP-launchable.

Files::

    ENCODER_DIR/encoder.json, encoder.safetensors     a pre-trained SIM(3) encoder (frozen later)
    OUT/rotation/, OUT/pose/, OUT/joint/             one training run per stage (checkpoints, log.csv)
    OUT/model/                                       the finished model (save_pretrained)
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from equigrasp._io import atomic_path, atomic_write
from equigrasp.errors import InvalidInputError, require
from equigrasp.geometry.so3 import random_rotation
from equigrasp.methods.geodexgrasp.config import GeoDexGraspConfig
from equigrasp.methods.geodexgrasp.model import STAGES, GeoDexGrasp
from equigrasp.methods.training import TrainConfig, fit, load_best
from equigrasp.models.pretrain import DisentangledPretrainer, PretrainConfig, stack_clouds
from equigrasp.models.sim3 import SIM3Encoder, Sim3EncoderConfig, Sim3Features

ENCODER_CONFIG, ENCODER_WEIGHTS = "encoder.json", "encoder.safetensors"


# --------------------------------------------------------------------------- pre-training
class _Pretraining(torch.nn.Module):
    """``loss(batch)`` for :func:`fit`: each cloud under a fresh Haar rotation (so the pose
    branch must track the pose), then L_pretrain."""

    def __init__(self, config: PretrainConfig, seed: int):
        super().__init__()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.model = DisentangledPretrainer(config)

    def loss(self, batch):
        points = batch["points"]
        Q = random_rotation(points.shape[0], generator=batch["generator"], dtype=points.dtype)
        return self.model.loss(points @ Q.transpose(-1, -2))


def pretrain(object_ids: Sequence[str], out: str | os.PathLike, config: PretrainConfig, train: TrainConfig, *,
             num_points: int, log: Callable[[str], None] | None = print) -> SIM3Encoder:
    """Pre-train the encoder on the objects' surface clouds (``num_points`` each) and write it
    into ``out`` (:func:`save_encoder`); resumable from ``out/checkpoints``."""
    from equigrasp.data.dataset import ObjectClouds

    require(len(object_ids) >= 1, "pretrain needs at least one object")
    clouds = ObjectClouds(None, num_points)
    return pretrain_clouds([clouds.full(i)[0] for i in object_ids], out, config, train, log=log)


def pretrain_clouds(clouds: torch.Tensor | Sequence[torch.Tensor], out: str | os.PathLike, config: PretrainConfig,
                    train: TrainConfig, *, log: Callable[[str], None] | None = print) -> SIM3Encoder:
    """Pre-train the encoder on ``clouds (K, N, 3)`` (object frames) with the shared trainer
    (:func:`~equigrasp.methods.training.fit`: AdamW, checkpoints, resume, ``out/log.csv``): each
    step draws ``train.batch_size`` clouds, each under a Haar-random rotation from the step's
    generator, and minimises L_pretrain. The weights are initialised from ``train.seed`` (the
    global RNG is left as it was). Writes the encoder into ``out``; returns it in eval mode."""
    items = [{"points": c} for c in stack_clouds(clouds, config.encoder.min_points)]
    module = _Pretraining(config, train.seed)
    fit(module, items, train, out, collate_fn=lambda b: {"points": torch.stack([x["points"] for x in b])}, log=log)
    encoder = module.model.encoder.eval()
    if _rank() == 0:
        save_encoder(encoder, out)
    return encoder


def save_encoder(encoder: SIM3Encoder, directory: str | os.PathLike) -> Path:
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    with atomic_path(directory / ENCODER_WEIGHTS) as tmp:
        save_file({k: v.detach().contiguous().clone() for k, v in encoder.state_dict().items()}, str(tmp))
    with atomic_write(directory / ENCODER_CONFIG, "w") as f:
        json.dump(dataclasses.asdict(encoder.config), f, indent=2)
    return directory


def load_encoder(directory: str | os.PathLike) -> SIM3Encoder:
    """The encoder :func:`save_encoder` wrote (or :func:`pretrain`)."""
    directory = Path(directory)
    require((directory / ENCODER_CONFIG).is_file() and (directory / ENCODER_WEIGHTS).is_file(),
            f"{directory} holds no pre-trained encoder ({ENCODER_CONFIG} + {ENCODER_WEIGHTS}); "
            "make one with `equigrasp pretrain`")
    try:
        encoder = SIM3Encoder(Sim3EncoderConfig(**json.loads((directory / ENCODER_CONFIG).read_text())))
        encoder.load_state_dict(load_file(str(directory / ENCODER_WEIGHTS)))
    except Exception as exc:  # noqa: BLE001 - any unreadable file or mismatch
        raise InvalidInputError(f"cannot load the encoder in {directory}: {type(exc).__name__}: {exc}") from None
    return encoder.eval()


# --------------------------------------------------------------------------- grasp training
class FeatureCache:
    """Frozen-encoder features per object, computed once, in the object frame, and moved to each
    item's frame on request. The encoder is SIM(3)-equivariant, so the features of an item cloud
    ``p_item = s R p_object + t`` are exactly the moved features (Theta_e rotated, Theta_i
    unchanged, Theta_c -> s R Theta_c + t, Theta_s -> s Theta_s): rotation and scale augmentation
    cost nothing. Point jitter and partial views change the cloud itself, so they are refused."""

    def __init__(self, model: GeoDexGrasp, dataset):
        self.features: dict[str, Sim3Features] = {}
        augment = dataset.augment
        require((augment is None or augment.jitter_std == 0) and not dataset.partial_view,
                "features can be cached only when every item of an object sees the same cloud up to a "
                "similarity (no point jitter, no partial views)")
        with torch.no_grad():
            for object_id, count in sorted(dataset.grasps_per_object().items()):
                if count == 0:
                    continue  # no passed grasps: the object has no items
                item = dataset[dataset_first_index(dataset, object_id)]
                features = model.features(item["points"][None].float())
                self.features[object_id] = _moved(features, *_inverse(item["transform"]))

    def __call__(self, object_ids: Sequence[str], transform: dict[str, torch.Tensor] | None = None) -> Sim3Features:
        """Features of the items of ``object_ids`` whose clouds are the object clouds moved by
        ``transform`` (a collated batch's ``transform``; None: the object frame)."""
        parts = [self.features[i] for i in object_ids]
        stacked = Sim3Features(*(torch.cat([getattr(p, f.name) for p in parts])
                                 for f in dataclasses.fields(Sim3Features)))
        if transform is None:
            return stacked
        return _moved(stacked, transform["rotation"].float(), transform["translation"].float(),
                      transform["scale"].float())


def _moved(features: Sim3Features, rotation: torch.Tensor, translation: torch.Tensor,
           scale: torch.Tensor) -> Sim3Features:
    """The features of the cloud ``s R p + t`` given those of ``p`` (rotation (B|1, 3, 3), ...)."""
    rotation = rotation.reshape(-1, 3, 3)
    scale = scale.reshape(-1)
    return Sim3Features(equivariant=features.equivariant @ rotation.transpose(1, 2), invariant=features.invariant,
                        centroid=scale[:, None] * (rotation @ features.centroid[:, :, None])[:, :, 0]
                        + translation.reshape(-1, 3), scale=scale * features.scale)


def _inverse(transform: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(R^T, -R^T t / s, 1 / s) of an item's ``p_item = s R p + t``."""
    rotation, translation, scale = (transform[k].double() for k in ("rotation", "translation", "scale"))
    inverse = rotation.transpose(-1, -2)
    return inverse.float(), (-(inverse @ translation) / scale).float(), (1 / scale).float()


def dataset_first_index(dataset, object_id: str) -> int:
    """Index of the first item of ``object_id`` in a :class:`GraspDataset`."""
    start = 0
    for oid, count in dataset.grasps_per_object().items():
        if oid == object_id:
            return start
        start += count
    raise InvalidInputError(f"object {object_id!r} is not in the dataset")


VAL_ITEMS = 256  # validation grasps per check (a fixed, evenly spread subset of the split)


def train_geodexgrasp(data: str | os.PathLike, out: str | os.PathLike, config: GeoDexGraspConfig,
                      train: TrainConfig, steps: dict[str, int], *, encoder: str | os.PathLike | None = None,
                      val_split: str | None = "val", augment=None, grasp_fraction: float = 1.0,
                      train_split: str = "train", log: Callable[[str], None] | None = print,
                      model_class: type = GeoDexGrasp) -> GeoDexGrasp:
    """Train on ``data``'s ``train_split`` (``train``, or a nested subset such as ``train_38`` for a
    scaling curve): stages in :data:`STAGES` order, ``steps[stage]`` each
    (0 skips one), then write ``out/model``.

    ``encoder``: a pre-trained encoder folder: loaded and frozen (features cached per object).
    Without it the encoder trains with every stage. Rerunning resumes every unfinished stage.

    ``val_split``: at every checkpoint the stage's loss is measured on up to :data:`VAL_ITEMS`
    grasps of this split (fixed items and noise) and logged as ``val/...``; each stage ends on
    its lowest validation loss (early stopping by model selection; the next stage starts from
    it). None, or a split without passed grasps: no validation, each stage ends on its last step.

    ``augment``: an :class:`~equigrasp.data.augment.Augmentation` of the training items (the
    coupled baseline trains with random rotations, like DexGraspAnything; the decoupled model
    is exactly equivariant and gains nothing from it). Validation items are never augmented.
    ``grasp_fraction``: train on this fraction of each object's grasps (data efficiency; the
    validation split stays whole).
    ``model_class``: :class:`GeoDexGrasp` or a subclass (the coupled baseline); it trains the
    stages of its ``stages``.
    """
    from equigrasp.data.dataset import GraspDataset, collate_grasps

    log = log if _rank() == 0 else None  # one progress log per run, not per DDP process
    unknown = sorted(set(steps) - set(STAGES))
    require(not unknown, f"unknown stages {unknown}; stages: {STAGES}")
    out = Path(out)
    require(train_split == "train" or train_split.startswith("train_"),
            f"train_split must be 'train' or one of its nested subsets ('train_<k>'), got {train_split!r}")
    dataset = GraspDataset(data, train_split, num_points=config.num_points, passed_only=True, augment=augment,
                           grasp_fraction=grasp_fraction)
    require(len(dataset) > 0, f"{data} has no passed grasps in its {train_split} split")
    first = dataset[0]["grasp"]
    require(first.hand == config.hand, f"{data} holds {first.hand!r} grasps; the config is for {config.hand!r}")
    model = model_class(config)
    frozen = encoder is not None
    if frozen:
        pretrained = load_encoder(encoder)
        require(pretrained.config == config.encoder, f"the encoder in {encoder} has another config than "
                f"this model's 'encoder' ({pretrained.config} vs {config.encoder}); use the same sizes")
        model.encoder.load_state_dict(pretrained.state_dict())
        model.encoder.requires_grad_(False)
    model.fit_normalizer_on(dataset)
    cache = FeatureCache(model, dataset) if frozen else None

    def collate(chunk):
        batch = collate_grasps(chunk)
        if cache is not None:
            batch["features"] = cache(batch["object_id"])
        return batch

    val_batches = _validation_batches(model, data, val_split, config, train.batch_size, frozen, log)
    stages = [s for s in model.stages if steps.get(s, 0) > 0]
    _check_stage_order(out, stages, steps)
    for stage in stages:
        if log is not None:
            log(f"stage {stage}: {steps[stage]} steps -> {out / stage}")
        # a stage-distinct seed: later stages do not replay an earlier stage's batches and noise
        stage_train = dataclasses.replace(train, steps=steps[stage], seed=train.seed + 1000 * STAGES.index(stage))
        validate = None if val_batches is None else _validator(model, val_batches, stage)
        fit(model, dataset, stage_train, out / stage, collate_fn=collate,
            parameters=model.stage_parameters(stage, train_encoder=not frozen), log=log,
            batch_extra={"stage": stage}, validate=validate, select=None if validate is None else "loss")
        best = load_best(out / stage, model) if validate is not None else None
        if best is not None and log is not None:
            log(f"stage {stage}: kept step {best['step']} (validation loss {best['value']:.4g})")
    if _rank() == 0:
        model.save_pretrained(out / "model")
    return model


def _validation_batches(model: GeoDexGrasp, data, split: str | None, config: GeoDexGraspConfig, batch_size: int,
                        frozen: bool, log) -> list[dict] | None:
    """Fixed validation batches (features attached when the encoder is frozen), or None."""
    from equigrasp.data.dataset import GraspDataset, collate_grasps, load_splits

    if split is None:
        return None
    if split not in load_splits(data):
        if log is not None:
            log(f"{data} has no split {split!r} (it has {sorted(load_splits(data))}): training without validation")
        return None
    try:
        dataset = GraspDataset(data, split, num_points=config.num_points, passed_only=True)
    except InvalidInputError:
        if log is not None:
            log(f"no passed grasps in split {split!r}: training without validation")
        return None
    count = min(VAL_ITEMS, len(dataset))
    index = torch.linspace(0, len(dataset) - 1, count).round().long().tolist()
    cache = FeatureCache(model, dataset) if frozen else None
    batches = []
    for start in range(0, count, batch_size):
        batch = collate_grasps([dataset[i] for i in index[start:start + batch_size]])
        if cache is not None:
            batch["features"] = cache(batch["object_id"], batch["transform"])
        batches.append(batch)
    return batches


def _validator(model: GeoDexGrasp, batches: list[dict], stage: str) -> Callable[[], dict[str, float]]:
    """Mean loss terms of ``stage`` over ``batches``, each with its own fixed noise seed."""
    def validate() -> dict[str, float]:
        sums: dict[str, float] = {}
        for k, batch in enumerate(batches):
            loss, terms = model.loss({**batch, "stage": stage, "generator": torch.Generator().manual_seed(k)})
            for name, value in {"loss": float(loss), **terms}.items():
                sums[name] = sums.get(name, 0.0) + value
        return {name: value / len(batches) for name, value in sums.items()}
    return validate


def _rank() -> int:
    """This process's DDP rank (torchrun's RANK before the process group exists), 0 without DDP."""
    return torch.distributed.get_rank() if torch.distributed.is_initialized() else int(os.environ.get("RANK", "0"))


def _check_stage_order(out: Path, stages: list[str], steps: dict[str, int]) -> None:
    """Each stage's checkpoint holds the whole model, so training an earlier stage further after a
    later one has started would be overwritten when the later stage resumes: refuse it."""
    for k, stage in enumerate(stages):
        done = _checkpoint_step(out / stage)
        later = [s for s in stages[k + 1:] if _checkpoint_step(out / s) > 0]
        if done < steps[stage] and later:
            raise InvalidInputError(f"{out}: stage {stage!r} would train to {steps[stage]} steps (it has {done}), but "
                                    f"the later stage {later[0]!r} already started from it; train into a new --out")


def _checkpoint_step(folder: Path) -> int:
    latest = folder / "checkpoints" / "latest.json"
    return int(json.loads(latest.read_text())["step"]) if latest.is_file() else 0


# --------------------------------------------------------------------------- the train command
def add_arguments(parser, *, rotation: bool = True) -> None:
    """``equigrasp train geodexgrasp``'s own flags (``rotation`` False: the coupled baseline's,
    which has no rotation stage)."""
    parser.add_argument("--encoder", default=None, help="pre-trained encoder folder (frozen); default: train it too")
    if rotation:
        parser.add_argument("--steps-rotation", type=int, default=1000, help="stage 2 (IPDF) steps (1000)")
    parser.add_argument("--steps-pose", type=int, default=1000, help="stage 3 (diffusion) steps (1000)")
    parser.add_argument("--steps-joint", type=int, default=0, help="joint fine-tuning steps (0)")
    parser.add_argument("--augment", choices=("none", "rotation"), default="none",
                        help="random SO(3) rotation of every training item ('rotation': what the coupled baseline "
                             "needs; the equivariant model gains nothing) (none)")
    parser.add_argument("--grasp-fraction", type=float, default=1.0,
                        help="train on this fraction of each object's grasps, a fixed nested subset (1)")
    parser.add_argument("--train-split", default="train",
                        help="train on this split, or a nested subset of it from the folder's subsets.json "
                             "(e.g. train_38 of shadow-v2, for a scaling curve) (train)")


def train_command(data: Sequence[str], out: str | os.PathLike, config: GeoDexGraspConfig, train: TrainConfig,
                  options: dict, log: Callable[[str], None] | None, *, model_class: type = GeoDexGrasp):
    """The registry's train entry: (model, steps per stage) from the parsed flags of :func:`add_arguments`."""
    from equigrasp.data.augment import Augmentation

    require(len(data) == 1, f"{model_class.method} trains on one dataset folder, got --data {','.join(data)}")
    steps = {stage: options[f"steps_{stage}"] for stage in model_class.stages}
    model = train_geodexgrasp(data[0], out, config, dataclasses.replace(train, steps=max(1, *steps.values())), steps,
                              encoder=options["encoder"], val_split=options["val_split"],
                              augment=Augmentation(rotation=True) if options["augment"] == "rotation" else None,
                              grasp_fraction=options["grasp_fraction"], train_split=options["train_split"], log=log,
                              model_class=model_class)
    return model, steps

"""The shared grasp evaluator: (object cloud, grasp) -> probability that the grasp passes the judge.

Method-agnostic: it sees only the cloud and the grasp, so it ranks the samples of any method
(``equigrasp sample --rank evaluator``), and it is differentiable in the grasp (guidance).

Everything it sees is expressed in the grasp's wrist frame, ``p_wrist = R^T (p - t)``, so its
output is exactly invariant to moving the object and the grasp together (any rigid motion,
tested). Inputs, for a cloud of ``num_points`` points with normals and a grasp (R, t, q):

* **hand side** (what decides contact and penetration): the hand's C contact candidates posed by
  the joints ``q`` (wrist frame), and for each the nearest cloud point: the offset to it, its
  distance, its normal and the signed distance along that normal (> 0: outside). Each candidate
  has a fixed identity (link, place on the pad), so the C x 11 numbers are flattened, not pooled.
* **object side**: a PointNet (shared MLP, max-pooled) over the ``local_points`` cloud points
  nearest to the hand (wrist-frame position, normal, distance to the nearest candidate): the
  shape around the hand.
* **joints**, scaled to [-1, 1] by their limits.

An MLP maps the three to one logit. Trained with binary cross-entropy on judged grasps
(:mod:`equigrasp.methods.evaluator_training`): the datasets' labelled positives and negatives and
the judged samples of the models themselves.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from equigrasp._io import atomic_path, atomic_write
from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.grasp import Grasp

METHOD = "grasp-evaluator"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
HAND_FEATURES = 11  # candidate (3), offset to the nearest cloud point (3), distance, its normal (3), signed distance


@dataclass(frozen=True)
class EvaluatorConfig:
    """Sizes of a :class:`GraspEvaluator` (validated on construction).

    hand: the registered hand it judges. num_points: cloud points it sees (a larger cloud is
    subsampled). local_points: of those, the ones nearest to the hand that the PointNet reads
    (at most ``num_points``). max_penetration: what it predicts: the judge's verdict (None), or
    the verdict and a penetration at most this (m) ("clean" success: the judge itself lets
    deeper grasps pass). point_width: PointNet width. width, depth: the head MLP. dropout: in the head
    (training only).
    """

    hand: str = "shadow"
    num_points: int = 512
    local_points: int = 128
    max_penetration: float | None = None
    point_width: int = 128
    width: int = 256
    depth: int = 2
    dropout: float = 0.1

    def __post_init__(self) -> None:
        require(isinstance(self.hand, str) and self.hand, f"EvaluatorConfig.hand must be a hand name, got {self.hand!r}")
        for name in ("num_points", "local_points", "point_width", "width", "depth"):
            require_int(getattr(self, name), f"EvaluatorConfig.{name}", 1, 1 << 16)
        require(isinstance(self.dropout, (int, float)) and not isinstance(self.dropout, bool)
                and 0 <= self.dropout < 1, f"EvaluatorConfig.dropout must be in [0, 1), got {self.dropout!r}")
        require(self.max_penetration is None or (isinstance(self.max_penetration, (int, float))
                                                 and not isinstance(self.max_penetration, bool)
                                                 and 0 < self.max_penetration < 1),
                f"EvaluatorConfig.max_penetration must be None or a depth in (0, 1) m, got {self.max_penetration!r}")
        require(self.local_points <= self.num_points, f"EvaluatorConfig.local_points ({self.local_points}) must "
                f"be at most num_points ({self.num_points})")

    def labels(self, shard) -> np.ndarray:
        """(B,) bool: what this evaluator predicts for a dataset shard's grasps (its verdicts, with
        ``max_penetration`` its ``penetration`` metric too)."""
        success = np.asarray(shard.success, dtype=bool)
        if self.max_penetration is None:
            return success
        require("penetration" in shard.metrics, f"the shard of {shard.object_id} has no penetration metric, which "
                                                "max_penetration needs")
        return success & (np.asarray(shard.metrics["penetration"]) <= self.max_penetration)

    @classmethod
    def from_dict(cls, data: dict) -> EvaluatorConfig:
        """The config of ``data`` (unknown keys refused, naming the known ones)."""
        require(isinstance(data, dict), f"an evaluator config must be a JSON object, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        require(not unknown, f"unknown evaluator config fields {unknown}; fields: {', '.join(sorted(known))}")
        return cls(**data)


def _mlp(sizes: list[int], dropout: float = 0.0) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if k < len(sizes) - 2:
            layers.append(nn.SiLU())
            if dropout:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class GraspEvaluator(nn.Module):
    """p(pass | cloud, grasp) for one hand; see the module docstring."""

    def __init__(self, config: EvaluatorConfig | None = None) -> None:
        from equigrasp.hands import get_hand

        super().__init__()
        self.config = EvaluatorConfig() if config is None else config
        self.hand = get_hand(self.config.hand)
        limits = self.hand.joint_limits.float()
        self.register_buffer("joint_low", limits[:, 0].clone(), persistent=False)
        self.register_buffer("joint_span", (limits[:, 1] - limits[:, 0]).clamp_min(1e-6).clone(), persistent=False)
        c = int(self.hand.contact_link_index.shape[0])
        w = self.config.point_width
        self.point_net = _mlp([7, w // 2, w, w])
        self.head = _mlp([c * HAND_FEATURES + w + self.hand.dof] + [self.config.width] * self.config.depth + [1],
                         self.config.dropout)

    # ------------------------------------------------------------------------------ features
    def logits(self, points: torch.Tensor, normals: torch.Tensor, grasp: Grasp) -> torch.Tensor:
        """(B,) logits for B grasps on B clouds ``points``, ``normals`` (B, N, 3) (object frame)."""
        b = len(grasp)
        require(grasp.hand == self.hand.name, f"this evaluator judges {self.hand.name} grasps, got {grasp.hand}")
        require(points.shape[0] == b and points.shape == normals.shape and points.shape[-1] == 3,
                f"need points and normals of shape ({b}, N, 3), got {tuple(points.shape)} and {tuple(normals.shape)}")
        R, t, q = (v.to(points.dtype) for v in (grasp.rotation, grasp.translation, grasp.joints))
        p = (points - t[:, None]) @ R  # rows: R^T (p - t)
        n = normals @ R
        eye = torch.eye(3, dtype=p.dtype).expand(b, 3, 3)
        h, _ = self.hand.contact_candidates(eye, torch.zeros(b, 3, dtype=p.dtype), q)  # (B, C, 3) wrist frame
        d = torch.cdist(h, p)  # (B, C, N)
        dist, nearest = d.min(dim=2)
        index = nearest[..., None].expand(-1, -1, 3)
        p_near, n_near = p.gather(1, index), n.gather(1, index)
        signed = ((h - p_near) * n_near).sum(-1, keepdim=True)
        hand_side = torch.cat([h, p_near - h, dist[..., None], n_near, signed], dim=-1).flatten(1)
        to_hand = d.min(dim=1).values  # (B, N)
        local = to_hand.topk(min(self.config.local_points, to_hand.shape[1]), dim=1, largest=False).indices
        index = local[..., None].expand(-1, -1, 3)
        near = torch.cat([p.gather(1, index), n.gather(1, index), to_hand.gather(1, local)[..., None]], dim=-1)
        object_side = self.point_net(near).max(dim=1).values
        joints = 2 * (q - self.joint_low) / self.joint_span - 1
        return self.head(torch.cat([hand_side, object_side, joints], dim=-1))[:, 0]

    def loss(self, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        """Binary cross-entropy on ``batch["success"]`` (a :func:`~equigrasp.data.dataset.collate_grasps`
        batch); each cloud is subsampled to ``num_points`` with ``batch["generator"]``."""
        points, normals = self.subsample(batch["points"], batch["normals"], batch.get("generator"))
        logits = self.logits(points, normals, batch["grasp"])
        labels = batch["success"].to(logits.dtype)
        loss = nn.functional.binary_cross_entropy_with_logits(logits, labels)
        accuracy = ((logits > 0) == (labels > 0.5)).float().mean()
        return loss, {"loss": float(loss.detach()), "accuracy": float(accuracy)}

    def subsample(self, points: torch.Tensor, normals: torch.Tensor,
                  generator: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, num_points, 3) random rows of every cloud (all of them when it has fewer)."""
        n = points.shape[1]
        if n <= self.config.num_points:
            return points, normals
        keep = torch.rand(points.shape[:2], generator=generator).argsort(dim=1)[:, :self.config.num_points]
        index = keep[..., None].expand(-1, -1, 3)
        return points.gather(1, index), normals.gather(1, index)

    # ------------------------------------------------------------------------------ use
    @torch.no_grad()
    def score(self, cloud: torch.Tensor, grasps: Grasp, *, generator: torch.Generator | None = None,
              chunk: int = 256) -> torch.Tensor:
        """(B,) probabilities that ``grasps`` pass, on one object seen as ``cloud`` (N, 6): points
        and unit normals, object frame (m). A cloud larger than ``num_points`` is subsampled once
        with ``generator`` (the same points for every grasp; None: a generator seeded 0, so the
        scores of one cloud are reproducible)."""
        from equigrasp.geometry.pointcloud import check_cloud

        cloud = check_cloud(cloud, "GraspEvaluator.score")
        require(cloud.shape[1] == 6, "GraspEvaluator.score needs a cloud with normals, (N, 6)")
        require_int(chunk, "chunk")
        was_training = self.training
        self.eval()
        try:
            generator = torch.Generator().manual_seed(0) if generator is None else generator
            points, normals = self.subsample(cloud[None, :, :3].float(), cloud[None, :, 3:].float(), generator)
            grasps = grasps.to(torch.float32)
            out = []
            for start in range(0, len(grasps), chunk):
                part = grasps[start:start + chunk]
                k = len(part)
                out.append(torch.sigmoid(self.logits(points.expand(k, -1, -1), normals.expand(k, -1, -1), part)))
            return torch.cat(out) if out else torch.zeros(0)
        finally:
            self.train(was_training)

    # ------------------------------------------------------------------------------ files
    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        """Write ``config.json`` and ``model.safetensors`` into ``directory`` (atomically)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().contiguous().clone() for k, v in self.state_dict().items()}
        with atomic_path(directory / WEIGHTS_FILE) as tmp:
            save_file(state, str(tmp), metadata={"method": METHOD})
        with atomic_write(directory / CONFIG_FILE, "w") as f:
            json.dump({"method": METHOD, "config": asdict(self.config)}, f, indent=2)
        return directory

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike) -> GraspEvaluator:
        """Rebuild exactly what :meth:`save_pretrained` wrote (clear errors for anything else)."""
        directory = Path(directory)
        path = directory / CONFIG_FILE
        require(path.is_file(), f"{directory} has no {CONFIG_FILE}; save an evaluator there with save_pretrained")
        try:
            saved = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InvalidInputError(f"{path} is not valid JSON ({exc})") from None
        require(isinstance(saved, dict) and saved.get("method") == METHOD and isinstance(saved.get("config"), dict),
                f"{path} is not a grasp evaluator config (it needs \"method\": \"{METHOD}\" and a \"config\" object)")
        model = cls(EvaluatorConfig.from_dict(saved["config"]))
        try:
            state = load_file(str(directory / WEIGHTS_FILE))
        except (OSError, SafetensorError) as exc:
            raise InvalidInputError(f"cannot read {directory / WEIGHTS_FILE}: {exc}") from None
        try:
            model.load_state_dict(state)
        except RuntimeError as exc:
            raise InvalidInputError(f"{directory / WEIGHTS_FILE} does not fit its config: "
                                    f"{str(exc).splitlines()[0]}") from None
        model.eval()
        return model


def is_evaluator(directory: str | os.PathLike) -> bool:
    """True when ``directory`` holds a saved grasp evaluator (its config says so)."""
    path = Path(directory) / CONFIG_FILE
    try:
        return json.loads(path.read_text()).get("method") == METHOD
    except (OSError, ValueError, AttributeError):
        return False


def top_k_success(scores: torch.Tensor, success: torch.Tensor, k: int) -> float:
    """Fraction of the ``k`` best-scored grasps (ties broken by position) that passed."""
    require(k >= 1, f"k must be >= 1, got {k}")
    order = torch.argsort(torch.as_tensor(scores, dtype=torch.float64), descending=True, stable=True)[:k]
    return float(torch.as_tensor(success)[order].double().mean())


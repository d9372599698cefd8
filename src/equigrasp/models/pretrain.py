"""Disentangled pre-training of the SIM(3) encoder (GeoDexGrasp, Key Design 1; appendix B.2.1).

A pose branch regresses a rotation ``R_r`` from Theta_e (VN layers -> two vectors -> Gram-Schmidt,
so ``R_r(Q X) = Q R_r(X)`` exactly); a shape branch (MLP) maps Theta_i to ``M`` points ``X_r`` in
a canonical frame (invariant). ``Y = X_r R_r^T`` (the paper's ``Y = X_r R_r`` in row form) is
compared with the normalised input ``(X - Theta_c) / Theta_s`` by the bidirectional squared
Chamfer distance ``L_pretrain`` (Key Design 1). No file IO and no training loop here: the
shared trainer runs it (:func:`equigrasp.methods.geodexgrasp.train.pretrain_clouds`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import torch
from torch import nn

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.geometry.pointcloud import knn
from equigrasp.geometry.so3 import rot6d_to_matrix
from equigrasp.models.sim3 import SIM3Encoder, Sim3EncoderConfig, normalize_cloud
from equigrasp.models.vn import VNLinear, VNLinearLeakyReLU
from equigrasp.models.vn_encoders import check_points

REDUCTIONS = ("mean", "sum")


def chamfer_distance(a: torch.Tensor, b: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """Bidirectional squared Chamfer distance, ``a (B, N, 3)``, ``b (B, M, 3)`` -> ``(B,)``.

    ``sum_{x in a} min_y |x - y|^2 + sum_{y in b} min_x |y - x|^2`` (L_pretrain, Key Design 1)
    with ``reduction="sum"``; ``"mean"`` averages each direction over its points instead, so the
    value does not grow with N and M. Exact distances, chunked (no ``N x M`` matrix at once).
    """
    check_points(a, "a")
    check_points(b, "b")
    require(a.shape[0] == b.shape[0], f"a and b must share the batch size, got {a.shape[0]} and {b.shape[0]}")
    require(reduction in REDUCTIONS, f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    d_ab = knn(a, b, 1)[0][..., 0].square()  # (B, N)
    d_ba = knn(b, a, 1)[0][..., 0].square()  # (B, M)
    if reduction == "sum":
        return d_ab.sum(1) + d_ba.sum(1)
    return d_ab.mean(1) + d_ba.mean(1)


@dataclass(frozen=True)
class PretrainConfig:
    """Disentangled pre-training model.

    Args:
        encoder: the SIM(3) encoder (a dict is converted).
        num_recon_points: M, points of the shape branch's reconstruction.
        pose_hidden: VN channels of the pose branch.
        shape_hidden: width of the shape-branch MLP (two hidden layers).
        reduction: of the Chamfer distance, "mean" or "sum" (see :func:`chamfer_distance`).
    """

    encoder: Sim3EncoderConfig = field(default_factory=Sim3EncoderConfig)
    num_recon_points: int = 1024
    pose_hidden: int = 64
    shape_hidden: int = 512
    reduction: str = "mean"

    def __post_init__(self) -> None:
        if isinstance(self.encoder, dict):
            object.__setattr__(self, "encoder", Sim3EncoderConfig(**self.encoder))
        require(isinstance(self.encoder, Sim3EncoderConfig),
                f"PretrainConfig.encoder must be a Sim3EncoderConfig or dict, got {type(self.encoder).__name__}")
        for name in ("num_recon_points", "pose_hidden", "shape_hidden"):
            require_int(getattr(self, name), f"PretrainConfig.{name}")
        require(self.reduction in REDUCTIONS, f"PretrainConfig.reduction must be one of {REDUCTIONS}, got {self.reduction!r}")


class PoseBranch(nn.Module):
    """Theta_e ``(B, C, 3)`` -> rotation ``R_r (B, 3, 3)`` in SO(3); ``R_r(Theta_e Q^T) = Q R_r(Theta_e)``."""

    def __init__(self, channels: int, hidden: int, negative_slope: float = 0.2) -> None:
        super().__init__()
        self.net = nn.Sequential(VNLinearLeakyReLU(channels, hidden, negative_slope), VNLinear(hidden, 2))

    def forward(self, theta_e: torch.Tensor) -> torch.Tensor:
        v = self.net(theta_e)  # (B, 2, 3): two equivariant column vectors
        return rot6d_to_matrix(v.flatten(1))  # Gram-Schmidt, columns [b1 b2 b1 x b2]


class DisentangledPretrainer(nn.Module):
    """Encoder + pose branch + shape branch; ``loss(points)`` is L_pretrain (Key Design 1)."""

    def __init__(self, config: PretrainConfig | None = None) -> None:
        super().__init__()
        self.config = config = PretrainConfig() if config is None else config
        c, h = config.encoder.dim, config.shape_hidden
        self.encoder = SIM3Encoder(config.encoder)
        self.pose = PoseBranch(c, config.pose_hidden, config.encoder.vn.negative_slope)
        self.shape = nn.Sequential(nn.Linear(c, h), nn.GELU(), nn.Linear(h, h), nn.GELU(),
                                   nn.Linear(h, 3 * config.num_recon_points))

    def forward(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        """``points (B, N, 3)`` -> dict of ``rotation (B, 3, 3)`` R_r, ``canonical (B, M, 3)`` X_r,
        ``reconstruction (B, M, 3)`` Y = X_r R_r^T, ``target (B, N, 3)`` the normalised input."""
        feats = self.encoder(points)
        rotation = self.pose(feats.equivariant)
        canonical = self.shape(feats.invariant).unflatten(-1, (self.config.num_recon_points, 3))
        target = (points - feats.centroid[:, None]) / feats.scale[:, None, None]
        return {"rotation": rotation, "canonical": canonical,
                "reconstruction": canonical @ rotation.transpose(-1, -2), "target": target}

    def loss(self, points: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """Mean over the batch of the Chamfer distance between Y and the normalised input."""
        out = self.forward(points)
        chamfer = chamfer_distance(out["reconstruction"], out["target"], self.config.reduction).mean()
        return chamfer, {"chamfer": float(chamfer.detach())}


def stack_clouds(clouds: torch.Tensor | Iterable[torch.Tensor], min_points: int) -> torch.Tensor:
    """``clouds (K, N, 3)`` (or K tensors of one shape) checked for pre-training: clear errors for
    mixed sizes, too few points and degenerate clouds."""
    if not isinstance(clouds, torch.Tensor):
        clouds = list(clouds)
        require(len(clouds) > 0, "clouds is empty; give at least one (N, 3) cloud")
        shapes = {tuple(c.shape) if isinstance(c, torch.Tensor) else None for c in clouds}
        if len(shapes) != 1 or None in shapes:
            raise InvalidInputError(f"clouds must be tensors of one shape (N, 3), got shapes {sorted(map(str, shapes))}; "
                                    "resample them to a common N")
        clouds = torch.stack(clouds)
    check_points(clouds, "clouds", min_points)
    normalize_cloud(clouds, min_points)  # rejects degenerate clouds up front
    return clouds

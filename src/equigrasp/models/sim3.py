"""SIM(3)-equivariant point-cloud encoder (GeoDexGrasp, Key Design 1; appendix B.2.1, Table 4).

``Theta = Phi(X) = (Theta_e, Theta_i, Theta_c, Theta_s)`` with, for any similarity
``X -> s X Q^T + tau`` (points ``p -> s Q p + tau``) and any permutation of the points:

- ``Theta_c`` centroid (mean of the points) -> ``s Q Theta_c + tau``;
- ``Theta_s`` RMS distance to the centroid -> ``s Theta_s``;
- ``Theta_e (C, 3)``: VN features of ``(X - Theta_c) / Theta_s`` -> ``Theta_e Q^T`` (each vector rotated);
- ``Theta_i (C,)``: invariant readout of ``Theta_e`` -> unchanged.

This is the paper's ``Gamma Theta = (Theta_e R, Theta_i, s Theta_c R + t, s Theta_s)`` written
in the row form of its equation, i.e. our column convention ``Theta_e Q^T``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.models.vn import VNInvariant
from equigrasp.models.vn_encoders import (
    VNEncoderConfig,
    VNPointNet,
    VNTransformer,
    check_points,
)

BACKBONES = {"vn_pointnet": VNPointNet, "vn_transformer": VNTransformer}
# A cloud whose RMS spread is below this many float eps times its largest coordinate is degenerate.
DEGENERATE_EPS_FACTOR = 1e3


@dataclass(frozen=True)
class Sim3EncoderConfig:
    """Settings of :class:`SIM3Encoder`.

    Args:
        backbone: "vn_transformer" (Table 4) or "vn_pointnet".
        vn: backbone settings (a dict is converted, so ``Sim3EncoderConfig(**json_dict)`` works).
        min_points: fewest points per cloud accepted; at least ``vn.knn`` and 2.
    """

    backbone: str = "vn_transformer"
    vn: VNEncoderConfig = field(default_factory=VNEncoderConfig)
    min_points: int = 16

    def __post_init__(self) -> None:
        if isinstance(self.vn, dict):
            object.__setattr__(self, "vn", VNEncoderConfig(**self.vn))
        require(isinstance(self.vn, VNEncoderConfig),
                f"Sim3EncoderConfig.vn must be a VNEncoderConfig or dict, got {type(self.vn).__name__}")
        require(self.backbone in BACKBONES,
                f"Sim3EncoderConfig.backbone must be one of {tuple(BACKBONES)}, got {self.backbone!r}")
        require_int(self.min_points, f"Sim3EncoderConfig.min_points (at least 2 and vn.knn = {self.vn.knn})",
                    max(2, self.vn.knn))

    @property
    def dim(self) -> int:
        """C: channels of Theta_e and size of Theta_i."""
        return self.vn.out_dim


@dataclass(frozen=True)
class Sim3Features:
    """Output of :class:`SIM3Encoder` (object frame of the input cloud).

    Attributes:
        equivariant: Theta_e ``(B, C, 3)``, rotation-equivariant, translation/scale-invariant.
        invariant: Theta_i ``(B, C)``, SIM(3)-invariant.
        centroid: Theta_c ``(B, 3)``, mean of the points (metres).
        scale: Theta_s ``(B,)``, RMS distance of the points to the centroid (metres), > 0.
    """

    equivariant: torch.Tensor
    invariant: torch.Tensor
    centroid: torch.Tensor
    scale: torch.Tensor


def normalize_cloud(points: torch.Tensor, min_points: int = 2) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``points (B, N, 3)`` -> ``(normalized (B, N, 3), centroid (B, 3), scale (B,))``.

    ``normalized = (points - centroid) / scale`` has zero mean and unit RMS radius. Raises
    :class:`InvalidInputError` on bad shapes, NaN/inf, too few points, or a degenerate cloud.
    """
    check_points(points, "points", min_points)
    centroid = points.mean(1)
    centred = points - centroid[:, None]
    scale = centred.square().sum(-1).mean(1).sqrt()
    tol = DEGENERATE_EPS_FACTOR * torch.finfo(points.dtype).eps * points.abs().amax(dim=(1, 2))
    bad = (scale <= tol).nonzero().flatten().tolist()
    if bad:
        raise InvalidInputError(
            f"point clouds {bad[:10]} are degenerate (all points identical, scale "
            f"{scale[bad[0]].item():.3g} m); give clouds with distinct points")
    return centred / scale[:, None, None], centroid, scale


class SIM3Encoder(nn.Module):
    """``points (B, N, 3)`` (object frame, metres) -> :class:`Sim3Features`.

    The backbone sees ``(X - Theta_c) / Theta_s``; its pooled features are Theta_e, and
    ``Theta_i = Linear(<Theta_e, frame>)`` with a learned equivariant 3-vector frame
    (:class:`~equigrasp.models.vn.VNInvariant`).
    """

    def __init__(self, config: Sim3EncoderConfig | None = None) -> None:
        super().__init__()
        self.config = config = Sim3EncoderConfig() if config is None else config
        self.backbone = BACKBONES[config.backbone](config.vn)
        self.readout = VNInvariant(config.dim, 3, config.vn.negative_slope)
        self.invariant_head = nn.Linear(self.readout.out_channels, config.dim)

    def forward(self, points: torch.Tensor) -> Sim3Features:
        normalized, centroid, scale = normalize_cloud(points, self.config.min_points)
        _, theta_e = self.backbone(normalized)
        theta_i = self.invariant_head(self.readout(theta_e))
        return Sim3Features(equivariant=theta_e, invariant=theta_i, centroid=centroid, scale=scale)

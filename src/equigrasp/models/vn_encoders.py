"""VN point-cloud encoders: VN-PointNet (Deng et al. 2021) and VN-Transformer (Assaad et al. 2022).

Both map a centred, scale-normalised cloud ``points (B, N, 3)`` to
``(per_point (B, out_dim, 3, N), pooled (B, out_dim, 3))`` (layout of :mod:`equigrasp.models.vn`),
equivariant to rotations of the input and to permutations of its points (per-point features
permute, pooled ones do not change). They are not translation- or scale-invariant by
themselves: :class:`equigrasp.models.sim3.SIM3Encoder` normalises first.

Input lifting (``knn``): with ``knn = k > 0`` each point gets the VN-DGCNN edge features of
its k nearest neighbours ``x_j`` (itself included), three vector channels
``(x_j - x, x, x x x_j)``, mapped by a VN layer to ``latent_dim`` channels and averaged over the
k edges (Deng et al. 2021, Sec. 4). With ``knn = 0`` the point itself is the one input channel.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.geometry.pointcloud import knn as knn_search
from equigrasp.geometry.so3 import check_last_dims
from equigrasp.models.vn import (
    VNLayerNorm,
    VNLeakyReLU,
    VNLinear,
    VNLinearLeakyReLU,
    VNMaxPool,
    VNMeanPool,
)

POOLINGS = ("mean", "max")


@dataclass(frozen=True)
class VNEncoderConfig:
    """Shared settings of both VN encoders (defaults: GeoDexGrasp appendix Table 4).

    Args:
        latent_dim: vector channels of the per-point hidden features (Table 4 "cdim" 32).
        out_dim: vector channels of the output features, C of Theta_e (Table 4 "dout" 256).
        pooling: "mean" (Table 4) or "max" (VN max-pool).
        knn: neighbours for the edge-feature lifting; 0 lifts each point as one vector channel.
        num_layers: VN-PointNet layers / VN-Transformer blocks.
        num_heads: attention heads (VN-Transformer only); must divide ``latent_dim``.
        mlp_ratio: hidden width of the transformer's VN MLP, in multiples of ``latent_dim``.
        negative_slope: of every VN leaky ReLU.
    """

    latent_dim: int = 32
    out_dim: int = 256
    pooling: str = "mean"
    knn: int = 16
    num_layers: int = 4
    num_heads: int = 4
    mlp_ratio: int = 2
    negative_slope: float = 0.2

    def __post_init__(self) -> None:
        for name in ("latent_dim", "out_dim", "num_layers", "num_heads", "mlp_ratio"):
            require_int(getattr(self, name), f"VNEncoderConfig.{name}")
        require_int(self.knn, "VNEncoderConfig.knn", 0)
        require(self.pooling in POOLINGS, f"VNEncoderConfig.pooling must be one of {POOLINGS}, got {self.pooling!r}")
        require(self.latent_dim % self.num_heads == 0,
                f"VNEncoderConfig.num_heads={self.num_heads} must divide latent_dim={self.latent_dim}")
        require(0.0 <= self.negative_slope < 1.0,
                f"VNEncoderConfig.negative_slope must be in [0, 1), got {self.negative_slope!r}")


def check_points(points: object, name: str = "points", min_points: int = 1) -> torch.Tensor:
    """Raise :class:`InvalidInputError` unless ``points`` is a finite float ``(B, N, 3)`` with N >= min_points."""
    check_last_dims(points, (3,), name)
    if points.dim() != 3:
        raise InvalidInputError(f"{name} must be (B, N, 3), got {tuple(points.shape)}; add a batch dim with [None]")
    if points.shape[1] < min_points or points.shape[0] < 1:
        raise InvalidInputError(
            f"{name} has shape {tuple(points.shape)}: need B >= 1 and at least {min_points} points per cloud; "
            "sample more points")
    if not torch.isfinite(points).all():
        raise InvalidInputError(f"{name} contains NaN or inf; drop or fix those points")
    return points


class VNLift(nn.Module):
    """Points ``(B, N, 3)`` -> per-point VN features ``(B, latent_dim, 3, N)`` (see module doc)."""

    def __init__(self, latent_dim: int, knn: int, negative_slope: float = 0.2) -> None:
        super().__init__()
        self.knn = knn
        self.edge = VNLinearLeakyReLU(3 if knn > 0 else 1, latent_dim, negative_slope)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        x = points.transpose(1, 2)[:, None]  # (B, 1, 3, N)
        if self.knn == 0:
            return self.edge(x)
        require(points.shape[1] >= self.knn, f"need at least knn={self.knn} points, got N={points.shape[1]}")
        _, idx = knn_search(points.detach(), points.detach(), self.knn)  # (B, N, k)
        nbr = torch.gather(points[:, None].expand(-1, points.shape[1], -1, -1), 2,
                           idx[..., None].expand(-1, -1, -1, 3))  # (B, N, k, 3)
        centre = points[:, :, None].expand_as(nbr)
        edges = torch.stack([nbr - centre, centre, torch.linalg.cross(centre, nbr, dim=-1)], 1)  # (B, 3, N, k, 3)
        return self.edge(edges.movedim(-1, 2)).mean(-1)  # (B, latent, 3, N)


def _pool(config: VNEncoderConfig) -> nn.Module:
    return VNMeanPool() if config.pooling == "mean" else VNMaxPool(config.out_dim)


class VNPointNet(nn.Module):
    """VN-PointNet: lift, ``num_layers`` per-point VN blocks, then per-point head on ``[x, mean(x)]``.

    ``points (B, N, 3)`` centred and normalised -> ``(per_point (B, out_dim, 3, N), pooled (B, out_dim, 3))``.
    """

    def __init__(self, config: VNEncoderConfig | None = None) -> None:
        super().__init__()
        self.config = config = VNEncoderConfig() if config is None else config
        c, s = config.latent_dim, config.negative_slope
        self.lift = VNLift(c, config.knn, s)
        self.layers = nn.ModuleList(VNLinearLeakyReLU(c, c, s) for _ in range(config.num_layers))
        self.head = VNLinear(2 * c, config.out_dim)  # per-point features with the global context
        self.pool = _pool(config)

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        check_points(points, "points", max(self.config.knn, 1))
        x = self.lift(points)
        for layer in self.layers:
            x = layer(x)
        x = torch.cat([x, x.mean(-1, keepdim=True).expand_as(x)], 1)
        per_point = self.head(x)
        return per_point, self.pool(per_point)


class VNMultiHeadAttention(nn.Module):
    """VN multi-head self-attention (Assaad et al. 2022, Sec. 3.2): ``(B, C, 3, N) -> (B, C, 3, N)``.

    ``Q, K, V = W_q x, W_k x, W_v x`` split into H heads of ``C/H`` channels; the score of points
    (n, m) is the Frobenius product ``<Q_n, K_m>_F / sqrt(3 C/H)`` (invariant), softmax over m,
    output ``sum_m a_nm V_m`` (equivariant), then ``W_o``. Flattening each head's ``(C/H, 3)``
    matrix to a vector turns the Frobenius product into a dot product, so torch's fused
    attention does the work.
    """

    def __init__(self, channels: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.q, self.k, self.v, self.o = (VNLinear(channels, channels) for _ in range(4))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, C, _, N = x.shape
        H = self.num_heads

        def heads(t: torch.Tensor) -> torch.Tensor:  # (B, C, 3, N) -> (B, H, N, 3C/H)
            return t.reshape(B, H, C // H, 3, N).permute(0, 1, 4, 2, 3).reshape(B, H, N, 3 * C // H)

        out = F.scaled_dot_product_attention(heads(self.q(x)), heads(self.k(x)), heads(self.v(x)))
        out = out.reshape(B, H, N, C // H, 3).permute(0, 1, 3, 4, 2).reshape(B, C, 3, N)
        return self.o(out)


class VNTransformerBlock(nn.Module):
    """Pre-norm block ``x + MHA(LN(x))``, then ``x + MLP(LN(x))``; MLP = VNLinear, VN leaky ReLU, VNLinear."""

    def __init__(self, channels: int, num_heads: int, mlp_ratio: int, negative_slope: float) -> None:
        super().__init__()
        hidden = channels * mlp_ratio
        self.norm1, self.norm2 = VNLayerNorm(channels), VNLayerNorm(channels)
        self.attn = VNMultiHeadAttention(channels, num_heads)
        self.mlp = nn.Sequential(VNLinear(channels, hidden), VNLeakyReLU(hidden, negative_slope),
                                 VNLinear(hidden, channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class VNTransformer(nn.Module):
    """VN-Transformer encoder: lift, ``num_layers`` blocks, VN layer norm, per-point ``VNLinear`` head.

    ``points (B, N, 3)`` centred and normalised -> ``(per_point (B, out_dim, 3, N), pooled (B, out_dim, 3))``.
    Attention is global over the N points (memory ``O(N)`` with the fused kernel, time ``O(N^2)``).
    """

    def __init__(self, config: VNEncoderConfig | None = None) -> None:
        super().__init__()
        self.config = config = VNEncoderConfig() if config is None else config
        c = config.latent_dim
        self.lift = VNLift(c, config.knn, config.negative_slope)
        self.blocks = nn.ModuleList(
            VNTransformerBlock(c, config.num_heads, config.mlp_ratio, config.negative_slope)
            for _ in range(config.num_layers))
        self.norm = VNLayerNorm(c)
        self.head = VNLinear(c, config.out_dim)
        self.pool = _pool(config)

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        check_points(points, "points", max(self.config.knn, 1))
        x = self.lift(points)
        for block in self.blocks:
            x = block(x)
        per_point = self.head(self.norm(x))
        return per_point, self.pool(per_point)

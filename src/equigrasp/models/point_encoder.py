"""Light point-cloud encoder: PointNet++ set abstraction + a small point transformer.

Used by the stage-3 denoiser of GeoDexGrasp ("Key Designs 3": the 3D features ``V`` "extracted
by a PointTransformer", appendix C.2.2 eq. 35). Pipeline for a cloud ``(B, N, 3|6)``:

1. ``M`` centres by farthest point sampling (:func:`equigrasp.geometry.pointcloud.farthest_point_sampling`).
   Without a generator the first centre is the point farthest from the cloud centroid (not index 0),
   so the centres, and hence the tokens, do not depend on the order of the points (exactly, up to
   ties in distances). With a generator the first centre is random (training augmentation).
2. ``k`` nearest points of each centre (:func:`equigrasp.geometry.pointcloud.knn`); relative
   coordinates ``(p - c) * coord_scale`` (plus the normals when ``use_normals``) through a shared
   MLP, max-pooled over the ``k`` neighbours (order-free), plus an MLP embedding of the centre.
3. ``layers`` pre-LayerNorm self-attention blocks over the ``M`` tokens, then a final LayerNorm.

Output: tokens ``(B, M, width)`` and centres ``(B, M, 3)`` in the frame of the input points.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.geometry.pointcloud import farthest_point_sampling, knn


@dataclass(frozen=True)
class PointEncoderConfig:
    """Sizes of :class:`PointEncoder` (validated on construction).

    num_tokens: M, the number of FPS centres / output tokens (<= points per cloud).
    k: neighbours grouped per centre (<= points per cloud).
    width: token size D (a multiple of ``heads``).
    layers: self-attention blocks over the tokens (0 = plain set abstraction).
    heads: attention heads.
    use_normals: feed the neighbours' normals (clouds must then be ``(B, N, 6)``); when False a
        ``(B, N, 6)`` cloud is accepted and its normals are ignored.
    coord_scale: coordinates are multiplied by this before the MLPs (1/m; e.g. 10 makes a 10 cm
        object span about 1). Only conditioning of the optimisation, not a normalisation.
    """

    num_tokens: int = 128
    k: int = 32
    width: int = 128
    layers: int = 1
    heads: int = 4
    use_normals: bool = False
    coord_scale: float = 1.0

    def __post_init__(self) -> None:
        owner = "PointEncoderConfig"
        for name in ("num_tokens", "k", "width", "heads"):
            require_int(getattr(self, name), f"{owner}.{name}")
        require_int(self.layers, f"{owner}.layers", 0)
        if self.width % self.heads:
            raise InvalidInputError(f"{owner}.width ({self.width}) must be a multiple of heads ({self.heads})")
        if not isinstance(self.use_normals, bool):
            raise InvalidInputError(f"{owner}.use_normals must be True or False, got {self.use_normals!r}")
        c = self.coord_scale
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) or c <= 0:
            raise InvalidInputError(f"{owner}.coord_scale must be a finite number > 0, got {c!r}")


@contextlib.contextmanager
def seeded_init(seed: int) -> Iterator[None]:
    """Run parameter initialisation from ``seed`` without touching the global CPU RNG state."""
    require_int(seed, "seed", 0)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def mlp(sizes: list[int], dropout: float = 0.0) -> nn.Sequential:
    """Linear layers of ``sizes`` with GELU (and dropout) between them, none after the last."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.GELU())
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class Attention(nn.Module):
    """Multi-head attention ``softmax(Q K^T / sqrt(d)) V`` (GeoDexGrasp appendix eqs. 36-39).

    ``forward(x (B, L, dim), kv)`` with ``kv = project_kv(context (Bc, M, kv_dim))``. When
    ``Bc == 1 < B`` the ``B * L`` queries are folded into one batch against the single context:
    exactly the broadcast result (rows of a softmax are independent) without copying K, V B times.
    """

    def __init__(self, dim: int, heads: int, kv_dim: int | None = None, dropout: float = 0.0) -> None:
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim if kv_dim is None else kv_dim, 2 * dim)
        self.out = nn.Linear(dim, dim)

    def project_kv(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys and values ``(Bc, heads, M, dim / heads)`` of ``context (Bc, M, kv_dim)`` (eqs. 37-38)."""
        Bc, M, _ = context.shape
        k, v = self.kv(context).view(Bc, M, 2, self.heads, -1).permute(2, 0, 3, 1, 4)
        return k, v

    def forward(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        k, v = kv
        B, L, D = x.shape
        fold = k.shape[0] == 1 and B > 1
        q = self.q(x.reshape(1, B * L, D) if fold else x)  # eq. 36
        q = q.view(q.shape[0], q.shape[1], self.heads, -1).transpose(1, 2)
        p = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=p)  # eq. 39
        return self.out(y.transpose(1, 2).reshape(B, L, D))


class SelfAttentionBlock(nn.Module):
    """Pre-LayerNorm transformer block: ``x + Attn(LN x)``, then ``x + MLP(LN x)``."""

    def __init__(self, dim: int, heads: int, mlp_ratio: int = 2, dropout: float = 0.0) -> None:
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attn = Attention(dim, heads, dropout=dropout)
        self.mlp = mlp([dim, mlp_ratio * dim, dim], dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.norm1(x)
        x = x + self.attn(h, self.attn.project_kv(h))
        return x + self.mlp(self.norm2(x))


def _gather(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``values (B, N, C)`` at ``index (B, ...)`` -> ``(B, ..., C)``."""
    B, _, C = values.shape
    flat = index.reshape(B, -1, 1).expand(-1, -1, C)
    return values.gather(1, flat).reshape(*index.shape, C)


def check_points(points: object, config: PointEncoderConfig, where: str) -> torch.Tensor:
    """Raise InvalidInputError unless ``points`` is a finite float (B, N, 3|6) cloud usable by ``config``."""
    require(isinstance(points, torch.Tensor) and points.is_floating_point(),
            f"{where}: points must be a float torch.Tensor (B, N, 3) or (B, N, 6), got "
            f"{type(points).__name__ if not isinstance(points, torch.Tensor) else points.dtype}")
    assert isinstance(points, torch.Tensor)
    require(points.dim() == 3 and points.shape[-1] in (3, 6),
            f"{where}: points must have shape (B, N, 3) or (B, N, 6) (xyz + normals), got {tuple(points.shape)}; "
            "add a batch dimension with points[None] for one cloud")
    require(not config.use_normals or points.shape[-1] == 6,
            f"{where}: use_normals=True needs points (B, N, 6) with normals in the last 3 columns, "
            f"got {tuple(points.shape)}")
    need = max(config.num_tokens, config.k)
    require(points.shape[1] >= need,
            f"{where}: each cloud needs at least max(num_tokens, k) = {need} points, got N = {points.shape[1]}")
    require(points.shape[0] >= 1, f"{where}: points has an empty batch")
    require(bool(torch.isfinite(points).all()), f"{where}: points has NaN or infinite values")
    return points


class PointEncoder(nn.Module):
    """Point cloud ``(B, N, 3|6)`` -> tokens ``(B, M, width)`` and centres ``(B, M, 3)`` (see module doc)."""

    def __init__(self, config: PointEncoderConfig | None = None, *, seed: int = 0) -> None:
        super().__init__()
        self.config = config = PointEncoderConfig() if config is None else config
        require(isinstance(config, PointEncoderConfig),
                f"PointEncoder needs a PointEncoderConfig, got {type(config).__name__}")
        D = config.width
        with seeded_init(seed):
            self.group_mlp = mlp([6 if config.use_normals else 3, D // 2, D])
            self.centre_mlp = mlp([3, D // 2, D])
            self.blocks = nn.ModuleList(SelfAttentionBlock(D, config.heads) for _ in range(config.layers))
            self.norm = nn.LayerNorm(D)

    def centre_indices(self, xyz: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """FPS indices ``(B, M)`` into ``xyz (B, N, 3)``; order-free start unless ``generator`` is given."""
        start = "farthest" if generator is None else "random"
        return farthest_point_sampling(xyz, self.config.num_tokens, generator=generator, start=start)

    def forward(
        self, points: torch.Tensor, *, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``points (B, N, 3|6)`` (xyz [+ unit normals], any frame, m) -> ``(tokens (B, M, D), centres (B, M, 3))``.

        ``generator``: None for the deterministic, point-order-free FPS start; a generator for a
        random start (each cloud's first centre drawn from it).
        """
        cfg = self.config
        check_points(points, cfg, "PointEncoder")
        xyz = points[..., :3]
        centres = _gather(xyz, self.centre_indices(xyz, generator))  # (B, M, 3)
        _, nbr = knn(centres, xyz, cfg.k)  # (B, M, k)
        rel = (_gather(xyz, nbr) - centres[:, :, None]) * cfg.coord_scale  # (B, M, k, 3)
        if cfg.use_normals:
            rel = torch.cat([rel, _gather(points[..., 3:], nbr)], dim=-1)
        x = self.group_mlp(rel).amax(dim=2) + self.centre_mlp(centres * cfg.coord_scale)
        for block in self.blocks:
            x = block(x)
        return self.norm(x), centres

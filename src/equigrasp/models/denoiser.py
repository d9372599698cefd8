"""Stage-3 noise-prediction network of GeoDexGrasp: ``eps_theta(h_t, t | X_hat, Theta_i, Theta_s)``.

``h = (t_hat, theta) in R^{3+K}`` is the root translation in the canonical frame of the sampled
root rotation plus the K joint angles ("Key Designs 3"); ``X_hat = X R^{-1}`` is the
canonicalised cloud. Conditioning, appendix C.2.2:

* eq. 33, ``Theta_mod = Theta_i (.) Theta_s``. ``Theta_s`` is one positive scalar per object (a
  length, m), so the literal product only rescales ``Theta_i`` by the size: the FiLM parameters
  of eq. 34 then move along a single direction as the size changes, and by an amount that
  depends on the length unit. Default ``scale_mode="embedding"``: ``Theta_mod = Theta_i (.)
  (1 + e(log Theta_s))`` with ``e`` a small learned MLP R -> R^C, i.e. the same Hadamard
  modulation with a learned per-channel function of the (unit-free up to an offset) log-size;
  the ``1 +`` keeps the shape features at initialisation. ``scale_mode="product"`` is the
  literal ``Theta_i * Theta_s``.
* eq. 34, ``[beta, gamma] = W_film Theta_mod + b_film`` (the gamma half of ``b_film`` starts
  at 1, so ``V_condition`` starts near ``V``).
* eq. 35, ``V_condition = gamma (.) V + beta`` on the point tokens ``V`` of :class:`PointEncoder`.
* eqs. 36-39, pose tokens ``phi(h_t, t)`` attend to ``V_condition`` (keys and values).

Pose tokens: an MLP maps ``h_t`` to ``pose_tokens`` tokens of size ``width`` (plus a learned
per-token embedding and the MLP of a sinusoidal time embedding, added to every token). We use a
few learned splits rather than hand-defined groups (translation / per-finger) so the network does
not depend on a hand's joint layout. Each of ``layers`` blocks is pre-LayerNorm: self-attention
among the pose tokens (when there are several), cross-attention to ``V_condition``, MLP, each
residual. Head: LayerNorm, flatten, linear to ``pose_dim``.

Many samples per cloud: encode the cloud once (:meth:`PoseDenoiser.encode_points`), pass
``tokens (1, M, D)``, ``shape (1, C)``, ``scale (1,)`` with ``h_t (n, P)``; the conditioning
and keys / values are computed once per call and shared by the ``n`` samples.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from torch import nn

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.models.point_encoder import (
    Attention,
    PointEncoder,
    PointEncoderConfig,
    check_points,
    mlp,
    seeded_init,
)

SCALE_MODES = ("embedding", "product")


@dataclass(frozen=True)
class DenoiserConfig:
    """Sizes of :class:`PoseDenoiser` (validated on construction; JSON via to_dict / from_dict).

    pose_dim: P = 3 + K. cond_dim: C, size of the invariant shape feature Theta_i.
    width: pose-token size (multiple of heads). heads, layers: attention heads and blocks.
    time_dim: sinusoidal time-embedding size (even). encoder: the point encoder's config.
    dropout: in attention and MLPs while training (draws from torch's global RNG, as nn.Dropout
    does; keep 0 for generator-reproducible training). pose_tokens: tokens h_t is split into.
    mlp_ratio: hidden size of the block MLPs / width. scale_mode: one of SCALE_MODES (module doc).
    context_dim: size of an extra per-sample input read with ``h_t`` by the pose embedding (0: none).
    """

    pose_dim: int
    cond_dim: int
    width: int = 128
    heads: int = 4
    layers: int = 3
    time_dim: int = 64
    encoder: PointEncoderConfig = field(default_factory=PointEncoderConfig)
    dropout: float = 0.0
    pose_tokens: int = 2
    mlp_ratio: int = 2
    scale_mode: str = "embedding"
    context_dim: int = 0

    def __post_init__(self) -> None:
        owner = "DenoiserConfig"
        if isinstance(self.encoder, dict):
            object.__setattr__(self, "encoder", PointEncoderConfig(**self.encoder))
        for name in ("pose_dim", "cond_dim", "width", "heads", "layers", "time_dim", "pose_tokens", "mlp_ratio"):
            require_int(getattr(self, name), f"{owner}.{name}")
        require_int(self.context_dim, f"{owner}.context_dim", 0)
        if self.width % self.heads:
            raise InvalidInputError(f"{owner}.width ({self.width}) must be a multiple of heads ({self.heads})")
        if self.time_dim % 2:
            raise InvalidInputError(f"{owner}.time_dim must be even (sin and cos halves), got {self.time_dim}")
        if not isinstance(self.encoder, PointEncoderConfig):
            raise InvalidInputError(f"{owner}.encoder must be a PointEncoderConfig or dict, got {self.encoder!r}")
        d = self.dropout
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not 0.0 <= d < 1.0:
            raise InvalidInputError(f"{owner}.dropout must be a number in [0, 1), got {d!r}")
        if self.scale_mode not in SCALE_MODES:
            raise InvalidInputError(f"{owner}.scale_mode must be one of {SCALE_MODES}, got {self.scale_mode!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (the encoder as a nested dict)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DenoiserConfig:
        return cls(**data)


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal embedding ``(B, dim)`` of timesteps ``t (B,)`` (integer or real): ``[cos, sin](t w_j)``."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device, dtype=torch.float64) / half)
    args = t.to(torch.float64)[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


def with_context(h_t: torch.Tensor, context: torch.Tensor | None, size: int) -> torch.Tensor:
    """``h_t`` with its per-sample context appended (what the pose embedding reads)."""
    if size == 0:
        require(context is None, "this denoiser takes no context (its config has context_dim 0)")
        return h_t
    require(isinstance(context, torch.Tensor) and tuple(context.shape) == (h_t.shape[0], size),
            f"context must be ({h_t.shape[0]}, {size}), got {tuple(getattr(context, 'shape', ())) or context!r}")
    return torch.cat([h_t, context.to(h_t.dtype)], dim=-1)


class _Block(nn.Module):
    """Pose-token block: [self-attention], cross-attention to V_condition (eqs. 36-39), MLP; pre-LN residuals."""

    def __init__(self, cfg: DenoiserConfig) -> None:
        super().__init__()
        W = cfg.width
        self.self_attn = Attention(W, cfg.heads, dropout=cfg.dropout) if cfg.pose_tokens > 1 else None
        self.norm_self = nn.LayerNorm(W) if cfg.pose_tokens > 1 else None
        self.norm_cross, self.norm_mlp = nn.LayerNorm(W), nn.LayerNorm(W)
        self.cross_attn = Attention(W, cfg.heads, kv_dim=cfg.encoder.width, dropout=cfg.dropout)
        self.mlp = mlp([W, cfg.mlp_ratio * W, W], cfg.dropout)

    def forward(self, x: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        if self.self_attn is not None and self.norm_self is not None:
            h = self.norm_self(x)
            x = x + self.self_attn(h, self.self_attn.project_kv(h))
        x = x + self.cross_attn(self.norm_cross(x), self.cross_attn.project_kv(condition))
        return x + self.mlp(self.norm_mlp(x))


def _check(x: object, name: str, trailing: tuple[int, ...], fix: str) -> torch.Tensor:
    require(isinstance(x, torch.Tensor), f"PoseDenoiser: {name} must be a torch.Tensor, got {type(x).__name__}")
    assert isinstance(x, torch.Tensor)
    want = "(B, " + ", ".join(map(str, trailing)) + ")" if trailing else "(B,)"
    require(x.dim() == 1 + len(trailing) and tuple(x.shape[1:]) == trailing,
            f"PoseDenoiser: {name} must have shape {want}, got {tuple(x.shape)}; {fix}")
    require(bool(torch.isfinite(x).all()) if x.is_floating_point() else True,
            f"PoseDenoiser: {name} has NaN or infinite values")
    return x


class PoseDenoiser(nn.Module):
    """``eps_theta``: noisy pose ``h_t (B, P)`` + timestep + object conditioning -> noise ``(B, P)``."""

    def __init__(self, config: DenoiserConfig, *, seed: int = 0) -> None:
        super().__init__()
        require(isinstance(config, DenoiserConfig), f"PoseDenoiser needs a DenoiserConfig, got {type(config).__name__}")
        self.config = cfg = config
        W, D, C = cfg.width, cfg.encoder.width, cfg.cond_dim
        self.encoder = PointEncoder(cfg.encoder, seed=seed)
        with seeded_init(seed + 1):
            self.scale_embed = mlp([1, W, C]) if cfg.scale_mode == "embedding" else None
            self.film = nn.Linear(C, 2 * D)  # eq. 34
            with torch.no_grad():
                self.film.bias[D:] += 1.0  # gamma starts near 1
            self.pose_embed = mlp([cfg.pose_dim + cfg.context_dim, W, cfg.pose_tokens * W])
            self.token_embed = nn.Parameter(0.02 * torch.randn(cfg.pose_tokens, W))
            self.time_embed = mlp([cfg.time_dim, W, W])
            self.blocks = nn.ModuleList(_Block(cfg) for _ in range(cfg.layers))
            self.norm = nn.LayerNorm(W)
            self.head = nn.Linear(cfg.pose_tokens * W, cfg.pose_dim)

    def encode_points(
        self, points: torch.Tensor, *, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``points (B, N, 3|6)`` canonicalised cloud -> ``(tokens (B, M, D), centres (B, M, 3))``.

        Pass ``tokens`` to :meth:`forward` to reuse them over sampler steps and samples.
        ``generator``: None = deterministic FPS (see :class:`PointEncoder`).
        """
        return self.encoder(points, generator=generator)

    def condition(self, tokens: torch.Tensor, shape: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        """``V_condition (Bc, M, D)`` from tokens ``V (Bt, M, D)``, ``Theta_i (Bs, C)``, ``Theta_s (Bs,)``; eqs. 33-35."""
        if self.scale_embed is not None:
            log_s = torch.log(scale)[:, None].to(shape.dtype)
            mod = shape * (1.0 + self.scale_embed(log_s))  # eq. 33 (learned per-channel scale code)
        else:
            mod = shape * scale[:, None].to(shape.dtype)  # eq. 33 literal
        beta, gamma = self.film(mod).chunk(2, dim=-1)  # eq. 34
        return gamma[:, None, :] * tokens + beta[:, None, :]  # eq. 35

    def forward(
        self,
        h_t: torch.Tensor,
        t: torch.Tensor,
        points: torch.Tensor | None = None,
        shape: torch.Tensor | None = None,
        scale: torch.Tensor | None = None,
        *,
        tokens: torch.Tensor | None = None,
        context: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Predicted noise ``(B, P)``.

        h_t: (B, P) noisy pose (canonical frame of the root rotation). t: (B,) or (1,) timesteps
        (integer, or real for continuous-time solvers), >= 0. points: (Bc, N, 3|6) canonicalised
        cloud, or tokens: (Bc, M, D) from :meth:`encode_points` (give exactly one). shape: (Bc, C)
        Theta_i. scale: (Bc,) Theta_s > 0. Every conditioning batch Bc is B or 1 (broadcast).
        context: (B, context_dim) when the config has one.
        """
        cfg = self.config
        P, C = cfg.pose_dim, cfg.cond_dim
        h_t = _check(h_t, "h_t", (P,), f"pose_dim is {P} (3 translation + K joints)")
        dtype = self.head.weight.dtype
        require(h_t.dtype == dtype, f"PoseDenoiser: h_t is {h_t.dtype} but the model is {dtype}; "
                "cast the inputs (or the model with .to(dtype))")
        B = h_t.shape[0]
        require(B >= 1, "PoseDenoiser: h_t has an empty batch")
        require((points is None) != (tokens is None),
                "PoseDenoiser: give exactly one of points (B, N, 3|6) and tokens (B, M, D) from encode_points")
        require(shape is not None and scale is not None,
                "PoseDenoiser: shape (B, C) Theta_i and scale (B,) Theta_s are required")
        t = _check(t, "t", (), "give one timestep per pose, shape (B,)")
        shape = _check(shape, "shape", (C,), f"cond_dim is {C}")
        scale = _check(scale, "scale", (), "give one scale per object, shape (B,)")
        for name, x in (("points", points), ("tokens", tokens), ("shape", shape), ("scale", scale)):
            require(not isinstance(x, torch.Tensor) or x.dtype == dtype, f"PoseDenoiser: {name} is "
                    f"{getattr(x, 'dtype', None)} but the model is {dtype}; cast it with .to({dtype})")
        require(bool((scale > 0).all()), f"PoseDenoiser: scale must be > 0 (object size, m), got min {scale.min().item():g}")
        require(bool((t >= 0).all()), f"PoseDenoiser: timesteps t must be >= 0, got min {t.min().item():g}")
        if tokens is None:
            cloud = check_points(points, cfg.encoder, "PoseDenoiser")
        else:
            D, M = cfg.encoder.width, cfg.encoder.num_tokens
            cloud = tokens = _check(tokens, "tokens", (M, D), "pass the tokens returned by encode_points")
        for name, x in (("t", t), ("points" if tokens is None else "tokens", cloud), ("shape", shape),
                        ("scale", scale)):
            require(x.shape[0] in (1, B),
                    f"PoseDenoiser: {name} batch {x.shape[0]} must equal the h_t batch {B} or be 1 (broadcast)")
        if tokens is None:
            tokens, _ = self.encode_points(cloud)
        condition = self.condition(tokens, shape, scale)  # (Bc, M, D)
        temb = self.time_embed(timestep_embedding(t, cfg.time_dim).to(h_t.dtype))  # (B|1, W)
        x = self.pose_embed(with_context(h_t, context, cfg.context_dim)).view(B, cfg.pose_tokens, cfg.width)
        x = x + self.token_embed + temb[:, None, :]
        for block in self.blocks:
            x = block(x, condition)
        return self.head(self.norm(x).flatten(1))

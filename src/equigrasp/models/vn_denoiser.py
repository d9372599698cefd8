"""A stage-3 denoiser whose point tokens are computed once per cloud, not once per sample.

GeoDexGrasp's stage 3 sees the cloud in each sampled wrist frame, ``x_hat = R^T (x - c)``. With
the point-token encoder of :mod:`equigrasp.models.denoiser` that costs one encoding (and one
key/value projection per block and sampler step) per sample. Here the tokens are
rotation-*equivariant* VN features ``V_m (J, 3)`` of the centred cloud, so the tokens of the
canonical cloud are exactly ``R^T V_m`` (equivariance), and attention to them never forms them:

* keys are linear in ``vec(R^T V_m)``, so ``q . K_m = sum_j (R a_j) . V_mj`` with ``a = W_k^T q``
  reshaped (J, 3): one small rotation of the query's coefficients per sample;
* values are linear too: ``sum_m w_m W_v vec(R^T V_m) = W_v vec(R^T sum_m w_m V_m)``.

Linear keys can only rank tokens along a direction (softmax of ``a . x`` picks the farthest
points along ``a``); they cannot express "tokens near this point", which needs ``|x|^2``. With
``invariant_keys`` each token also carries its rotation-invariant Gram features ``V_m V_m^T``
(inner products of its vectors, the centre's squared norm among them), added to its key and
value by their own linear maps: exact equivariance is kept, and a query can attend by distance.

Per sampler step this costs O(S L J (W + M)) for S samples, L pose tokens, M tokens, instead of
O(S M W^2) per block. FiLM (eqs. 33-35) scales the tokens' vector channels by gamma(Theta_i,
Theta_s) (a per-channel scale keeps equivariance) and adds beta(Theta_i, Theta_s) to every
canonical token, ``vec(R^T gamma V_m) + beta``: beta shifts all logits of a query equally (no
effect through the softmax), so it enters exactly as ``W_v beta`` added to the attention output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from equigrasp.errors import require, require_int
from equigrasp.geometry.pointcloud import farthest_point_sampling, knn
from equigrasp.models.denoiser import timestep_embedding, with_context
from equigrasp.models.point_encoder import (
    Attention,
    _gather,
    mlp,
)
from equigrasp.models.vn import VNLinearLeakyReLU


@dataclass(frozen=True)
class VNDenoiserConfig:
    """Sizes of :class:`VNPoseDenoiser`.

    pose_dim: P; cond_dim: C of Theta_i. num_tokens (M) FPS centres, each summarising its ``k``
    nearest points in ``channels`` vectors (:class:`VNTokenEncoder`, ``vn_layers`` extra VN
    layers); ``coord_scale`` multiplies coordinates (1/m). width, heads,
    layers, time_dim, pose_tokens, mlp_ratio: as :class:`~equigrasp.models.denoiser.DenoiserConfig`.
    invariant_keys: tokens also carry their invariant Gram features in keys and values (see the
    module notes; False: linear keys only, as in the shipped v1 model).
    context_dim: size of an extra per-sample input read with ``h_t`` by the pose embedding (0:
    none); GeoDexGrasp's ``local_geometry`` puts there the cloud around the noisy hand.
    """

    pose_dim: int
    cond_dim: int
    num_tokens: int = 64
    k: int = 16
    channels: int = 16
    vn_layers: int = 1
    coord_scale: float = 10.0
    width: int = 128
    heads: int = 4
    layers: int = 3
    time_dim: int = 64
    pose_tokens: int = 2
    mlp_ratio: int = 2
    invariant_keys: bool = False
    context_dim: int = 0

    def __post_init__(self) -> None:
        for name in ("pose_dim", "cond_dim", "num_tokens", "k", "channels", "width", "heads", "layers",
                     "time_dim", "pose_tokens", "mlp_ratio"):
            require_int(getattr(self, name), f"VNDenoiserConfig.{name}")
        require_int(self.vn_layers, "VNDenoiserConfig.vn_layers", 0)
        require_int(self.context_dim, "VNDenoiserConfig.context_dim", 0)
        require(self.width % self.heads == 0, f"width ({self.width}) must be a multiple of heads ({self.heads})")
        require(self.time_dim % 2 == 0, f"time_dim must be even, got {self.time_dim}")
        require(self.coord_scale > 0, f"coord_scale must be > 0, got {self.coord_scale}")

    @property
    def vectors(self) -> int:
        """J, vectors per token: the pooled VN channels and the token's centre."""
        return self.channels + 1


class VNTokenEncoder(nn.Module):
    """Centred cloud ``(B, N, 3)`` -> equivariant tokens ``(B, M, J, 3)``: ``tokens(Q x) = Q tokens(x)``.

    A VN set abstraction: M farthest-point centres c (order-free, rotation-invariant choice), each
    with its k nearest points p; per neighbour the two vectors ``(p - c, c)`` go through a shared
    VN MLP (``1 + vn_layers`` layers) and are averaged over the k neighbours; the token is those
    ``channels`` vectors plus the centre itself.
    """

    def __init__(self, config: VNDenoiserConfig):
        super().__init__()
        self.config = config
        C = config.channels
        self.mlp = nn.Sequential(VNLinearLeakyReLU(2, C), *(VNLinearLeakyReLU(C, C) for _ in range(config.vn_layers)))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # Models saved before FPS came from geometry hold an unused point encoder's weights under
        # ``_fps.``: they are dropped, so those models load as they were saved.
        for key in [k for k in state_dict if k.startswith(prefix + "_fps.")]:
            del state_dict[key]
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        need = max(cfg.num_tokens, cfg.k)
        require(points.dim() == 3 and points.shape[-1] == 3 and points.shape[1] >= need,
                f"VNTokenEncoder: points must be (B, N >= {need}, 3), got {tuple(points.shape)}")
        require(bool(torch.isfinite(points).all()), "VNTokenEncoder: points has NaN or infinite values")
        xyz = points * cfg.coord_scale
        centres_index = farthest_point_sampling(points, cfg.num_tokens, start="farthest")  # (B, M), order-free
        centres = _gather(xyz, centres_index)  # (B, M, 3)
        _, nbr = knn(centres, xyz, cfg.k)  # (B, M, k)
        rel = _gather(xyz, nbr) - centres[:, :, None]  # (B, M, k, 3)
        edges = torch.stack([rel, centres[:, :, None].expand_as(rel)], dim=1)  # (B, 2, M, k, 3)
        x = self.mlp(edges.movedim(-1, 2)).mean(-1)  # VN layout (B, C, 3, M, k) -> (B, C, 3, M)
        return torch.cat([x.permute(0, 3, 1, 2), centres[:, :, None]], dim=2)  # (B, M, J, 3)


def gram_features(tokens: torch.Tensor) -> torch.Tensor:
    """``(B, M, J, 3)`` -> ``(B, M, J (J + 1) / 2)``: the upper triangle of each token's Gram matrix
    ``V V^T`` (invariant under ``V -> V R``)."""
    J = tokens.shape[2]
    rows, cols = torch.triu_indices(J, J)
    return torch.einsum("bmia,bmja->bmij", tokens, tokens)[:, :, rows, cols]


class CanonicalCrossAttention(nn.Module):
    """Queries ``(S, L, W)`` attend to ``R^T V`` for tokens ``V (Bc, M, J, 3)`` (Bc = S or 1) and
    rotations ``R (S, 3, 3)``, with per-vector-channel scales ``gamma (Bc, J)``; see the module doc."""

    def __init__(self, width: int, heads: int, vectors: int, invariants: int = 0):
        super().__init__()
        self.heads, self.vectors = heads, vectors
        self.q = nn.Linear(width, width)
        self.k = nn.Linear(3 * vectors, width, bias=False)  # a key bias shifts a query's logits equally
        self.v = nn.Linear(3 * vectors, width)
        self.k_inv = nn.Linear(invariants, width, bias=False) if invariants else None
        self.v_inv = nn.Linear(invariants, width, bias=False) if invariants else None
        self.out = nn.Linear(width, width)

    def forward(self, x: torch.Tensor, tokens: torch.Tensor, rotation: torch.Tensor, gamma: torch.Tensor,
                beta: torch.Tensor | None = None, invariants: torch.Tensor | None = None) -> torch.Tensor:
        """``beta (Bc, 3J)``: the FiLM shift of the canonical tokens (None: 0); ``invariants
        (Bc, M, F)``: the tokens' invariant features (with ``invariant_keys``)."""
        S, L, W = x.shape
        H, J = self.heads, self.vectors
        d = W // H
        scaled = tokens * gamma[:, None, :, None]  # (Bc, M, J, 3)
        q = self.q(x).view(S, L, H, d)
        a = torch.einsum("slhd,hdja->slhja", q, self.k.weight.view(H, d, J, 3))  # W_k^T q, canonical coords
        a = torch.einsum("sab,slhjb->slhja", rotation, a)  # (R a) . V = a . (R^T V)
        pair = "slhja,smja->slhm" if scaled.shape[0] == S else "slhja,mja->slhm"
        values = scaled if scaled.shape[0] == S else scaled[0]
        logits = torch.einsum(pair, a, values)
        if self.k_inv is not None:  # q . W_ki f_m: invariant, the same in every frame
            keys = self.k_inv(invariants).view(*invariants.shape[:2], H, d)  # (Bc, M, H, d)
            logits = logits + (torch.einsum("slhd,smhd->slhm", q, keys) if keys.shape[0] == S
                               else torch.einsum("slhd,mhd->slhm", q, keys[0]))
        weights = torch.softmax(logits / math.sqrt(d), dim=-1)  # eq. 39
        pooled = torch.einsum("slhm,smja->slhja" if scaled.shape[0] == S else "slhm,mja->slhja", weights, values)
        canonical = torch.einsum("sba,slhjb->slhja", rotation, pooled)  # R^T sum_m w_m V_m
        out = torch.einsum("slhja,hdja->slhd", canonical, self.v.weight.view(H, d, J, 3)) + self.v.bias.view(H, d)
        if self.v_inv is not None:
            inv = self.v_inv(invariants).view(*invariants.shape[:2], H, d)  # (Bc, M, H, d)
            out = out + (torch.einsum("slhm,smhd->slhd", weights, inv) if inv.shape[0] == S
                         else torch.einsum("slhm,mhd->slhd", weights, inv[0]))
        out = out.reshape(S, L, W)
        if beta is not None:  # the attention weights sum to 1: sum_m w_m W_v beta = W_v beta
            out = out + (beta @ self.v.weight.T)[:, None, :]
        return self.out(out)


class _Block(nn.Module):
    def __init__(self, cfg: VNDenoiserConfig):
        super().__init__()
        W = cfg.width
        self.self_attn = Attention(W, cfg.heads) if cfg.pose_tokens > 1 else None
        self.norm_self = nn.LayerNorm(W) if cfg.pose_tokens > 1 else None
        self.norm_cross, self.norm_mlp = nn.LayerNorm(W), nn.LayerNorm(W)
        invariants = cfg.vectors * (cfg.vectors + 1) // 2 if cfg.invariant_keys else 0
        self.cross_attn = CanonicalCrossAttention(W, cfg.heads, cfg.vectors, invariants)
        self.mlp = mlp([W, cfg.mlp_ratio * W, W])

    def forward(self, x, tokens, rotation, gamma, beta, invariants=None):
        if self.self_attn is not None:
            h = self.norm_self(x)
            x = x + self.self_attn(h, self.self_attn.project_kv(h))
        x = x + self.cross_attn(self.norm_cross(x), tokens, rotation, gamma, beta, invariants)
        return x + self.mlp(self.norm_mlp(x))


class VNPoseDenoiser(nn.Module):
    """``eps_theta(h_t, t | cloud seen in frame R, Theta_i, Theta_s)`` with tokens encoded once per cloud."""

    def __init__(self, config: VNDenoiserConfig, *, seed: int = 0):
        super().__init__()
        self.config = cfg = config
        W = cfg.width
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.tokens = VNTokenEncoder(cfg)
            self.scale_embed = mlp([1, W, cfg.cond_dim])
            self.film = nn.Linear(cfg.cond_dim, 4 * cfg.vectors)  # eq. 34: gamma (J) and beta (3J)
            with torch.no_grad():
                self.film.bias[:cfg.vectors] += 1.0  # gamma starts near 1
            self.pose_embed = mlp([cfg.pose_dim + cfg.context_dim, W, cfg.pose_tokens * W])
            self.token_embed = nn.Parameter(0.02 * torch.randn(cfg.pose_tokens, W))
            self.time_embed = mlp([cfg.time_dim, W, W])
            self.blocks = nn.ModuleList(_Block(cfg) for _ in range(cfg.layers))
            self.norm = nn.LayerNorm(W)
            self.head = nn.Linear(cfg.pose_tokens * W, cfg.pose_dim)

    def encode_points(self, points: torch.Tensor) -> torch.Tensor:
        """Centred cloud ``(Bc, N, 3)`` (object frame minus Theta_c) -> tokens ``(Bc, M, J, 3)``."""
        return self.tokens(points[..., :3])

    def film_terms(self, shape: torch.Tensor, scale: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """FiLM ``gamma (Bc, J)`` and ``beta (Bc, 3J)`` from Theta_i ``(Bc, C)`` and Theta_s ``(Bc,)``
        (eqs. 33-34; the scale enters as a learned per-channel code of log Theta_s)."""
        mod = shape * (1.0 + self.scale_embed(torch.log(scale)[:, None].to(shape.dtype)))
        film = self.film(mod)
        return film[:, :self.config.vectors], film[:, self.config.vectors:]

    def forward(self, h_t: torch.Tensor, t: torch.Tensor, tokens: torch.Tensor, rotation: torch.Tensor,
                shape: torch.Tensor, scale: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        """Predicted noise ``(S, P)`` for ``h_t (S, P)``, ``t (S,)``, tokens ``(Bc, M, J, 3)`` of the
        centred cloud, the frame ``rotation (S, 3, 3)`` the pose is expressed in, Theta_i ``(Bc, C)``,
        Theta_s ``(Bc,)`` (Bc = S or 1), and ``context (S, context_dim)`` when the config has one."""
        cfg = self.config
        S = h_t.shape[0]
        require(h_t.dim() == 2 and h_t.shape[1] == cfg.pose_dim, f"h_t must be (S, {cfg.pose_dim}), got {tuple(h_t.shape)}")
        h_t = with_context(h_t, context, cfg.context_dim)
        require(rotation.shape == (S, 3, 3), f"rotation must be ({S}, 3, 3), got {tuple(rotation.shape)}")
        require(tokens.shape[0] in (1, S) and shape.shape[0] == tokens.shape[0],
                f"tokens and shape must have batch {S} or 1, got {tokens.shape[0]} and {shape.shape[0]}")
        gamma, beta = self.film_terms(shape, scale)
        invariants = gram_features(tokens * gamma[:, None, :, None]) if cfg.invariant_keys else None
        temb = self.time_embed(timestep_embedding(t, cfg.time_dim).to(h_t.dtype))
        x = self.pose_embed(h_t).view(S, cfg.pose_tokens, cfg.width) + self.token_embed + temb[:, None, :]
        for block in self.blocks:
            x = block(x, tokens, rotation, gamma, beta, invariants)
        return self.head(self.norm(x).flatten(1))

"""Rotation-equivariant Implicit-PDF head ``p(R | xi)`` on SO(3) (GeoDexGrasp Key Design 2, App. C.1).

Conditioning ``xi = (vectors (B, V, 3), invariant (B, D))``: under an object rotation ``Q`` every
row ``v`` of ``vectors`` becomes ``Q v`` and ``invariant`` is unchanged; a query ``R`` (wrist
rotation, object frame) becomes ``Q R``. The logit ``f(xi, R)`` sees the (VN-mixed) vectors only
in the query's frame, ``u = R^T (W v)``, so ``f(Q xi, Q R) = f(xi, R)`` exactly; ``R`` itself is
never an input. ``u`` is Fourier-encoded as eq. 23 (plus the raw values), concatenated with the
invariant features and fed to an MLP (Table 6: 1 frequency, [256, 256, 256], 4096 queries).

Measure: densities are w.r.t. the Haar measure normalised so that SO(3) has volume ``pi^2``
(IPDF's and :mod:`equigrasp.geometry.rotation_grid`'s convention; the uniform density is
``1 / pi^2``). ``log_prob`` normalises on the equivolumetric grid ``{F(xi) G_i}`` (eq. 21/22,
cell volume ``pi^2 / N``), rotated by an equivariant frame ``F(Q xi) = Q F(xi)``, so the
normaliser is exactly invariant and, for one generator state, ``sample(Q xi) = Q sample(xi)``.
The training loss (eq. 24) normalises on the ground truth plus ``num_queries - 1`` uniform draws
with ``V = pi^2 / num_queries`` (eq. 21), IPDF's training scheme.

Degenerate ``xi`` (all vectors ~0, e.g. a sphere, or all parallel): ``F`` falls back to fixed
world axes, so it is still a rotation and every density still normalises, but ``F`` -- and hence
the normaliser and the samples -- are then only approximately equivariant (up to grid error).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.geometry import so3
from equigrasp.geometry.rotation_grid import SO3_VOLUME, cell_volume, so3_grid

MAX_GRID_LEVEL = 4  # level 5 is 2.4M MLP evaluations per example
_ZERO_NORM = 1e-12  # vectors shorter than this (any dtype) count as zero for the frame


@dataclass(frozen=True)
class IPDFConfig:
    """Hyper-parameters of :class:`EquivariantIPDF` (defaults: GeoDexGrasp Table 6).

    ``num_vectors``: V rows of the equivariant conditioning; ``invariant_dim``: D (0 allowed);
    ``mix_channels``: VN linear mixing ``V -> C`` (no bias) before the frame change, 0 = none;
    ``fourier_components``: m of eq. 23 (0 = raw values only); ``grid_level``: IPDF grid level
    (``72 * 8^level`` cells, level 2 = 4608) for normalisation and sampling.
    """

    num_vectors: int
    invariant_dim: int = 0
    mix_channels: int = 32
    fourier_components: int = 1
    hidden_sizes: tuple[int, ...] = (256, 256, 256)
    num_queries: int = 4096
    grid_level: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))
        for name, low in (("num_vectors", 1), ("invariant_dim", 0), ("mix_channels", 0),
                          ("fourier_components", 0), ("num_queries", 2)):
            require_int(getattr(self, name), f"IPDFConfig.{name}", low)
        require(bool(self.hidden_sizes), "IPDFConfig.hidden_sizes must be a non-empty list, e.g. [256, 256, 256]")
        for i, size in enumerate(self.hidden_sizes):
            require_int(size, f"IPDFConfig.hidden_sizes[{i}]")
        require_int(self.grid_level, "IPDFConfig.grid_level", 0)
        require(self.grid_level <= MAX_GRID_LEVEL, f"IPDFConfig.grid_level={self.grid_level!r}; allowed: "
                f"{list(range(MAX_GRID_LEVEL + 1))} (72 * 8^level cells; 2 = 4608)")


def jitter_radius(num_cells: int) -> float:
    """Radius ``r`` of the rotation ball with the volume of one cell: ``pi (r - sin r) = pi^2 / N``.

    (The Haar ball of radius ``r`` has volume ``pi (r - sin r)`` in the volume-``pi^2`` measure.)
    """
    target, lo, hi = cell_volume(num_cells) / math.pi, 0.0, math.pi
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid - math.sin(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


class EquivariantIPDF(nn.Module):
    """``f(xi, R)`` -> logit; densities, NLL, samples and modes of ``p(R | xi)`` on SO(3)."""

    def __init__(self, config: IPDFConfig | dict) -> None:
        super().__init__()
        self.config = config if isinstance(config, IPDFConfig) else IPDFConfig(**config)
        cfg = self.config
        channels = cfg.mix_channels or cfg.num_vectors
        if cfg.mix_channels:
            bound = 1.0 / math.sqrt(cfg.num_vectors)
            self.mix = nn.Parameter(torch.empty(cfg.mix_channels, cfg.num_vectors).uniform_(-bound, bound))
        else:
            self.register_parameter("mix", None)
        h = cfg.hidden_sizes
        self.input = nn.Linear(3 * channels * (1 + 2 * cfg.fourier_components), h[0])
        self.input_invariant = nn.Linear(cfg.invariant_dim, h[0], bias=False) if cfg.invariant_dim else None
        layers: list[nn.Module] = []
        for a, b in zip(h, h[1:] + (1,), strict=True):
            layers += [nn.ReLU(), nn.Linear(a, b)]
        self.trunk = nn.Sequential(*layers)

    # ---------------------------------------------------------------- inputs
    def _check_xi(self, vectors: torch.Tensor, invariant: torch.Tensor | None) -> torch.Tensor | None:
        cfg, ref = self.config, self.input.weight
        so3.check_last_dims(vectors, (3,), "vectors")
        require(vectors.dim() == 3 and vectors.shape[0] >= 1 and vectors.shape[1] == cfg.num_vectors,
                f"vectors must be (B, {cfg.num_vectors}, 3) with B >= 1, got {tuple(vectors.shape)}")
        require(vectors.dtype == ref.dtype and vectors.device == ref.device,
                f"vectors are {vectors.dtype} on {vectors.device} but the model is {ref.dtype} on {ref.device}; "
                "convert one of them (.to(...), model.double())")
        require(bool(torch.isfinite(vectors).all()), "vectors contain NaN or inf; clean the conditioning features")
        if cfg.invariant_dim == 0:
            require(invariant is None or (torch.is_tensor(invariant) and invariant.numel() == 0),
                    "invariant must be None (or empty) for IPDFConfig.invariant_dim=0")
            return None
        require(torch.is_tensor(invariant), f"invariant must be a (B, {cfg.invariant_dim}) tensor, got {type(invariant).__name__}")
        require(tuple(invariant.shape) == (vectors.shape[0], cfg.invariant_dim),
                f"invariant must be (B, D) = ({vectors.shape[0]}, {cfg.invariant_dim}), got {tuple(invariant.shape)}")
        require(invariant.dtype == ref.dtype, f"invariant is {invariant.dtype}, the model is {ref.dtype}; convert it")
        require(bool(torch.isfinite(invariant).all()), "invariant contains NaN or inf; clean the conditioning features")
        return invariant

    def _check_rotations(self, rotations: torch.Tensor, batch: int, name: str) -> torch.Tensor:
        so3.check_last_dims(rotations, (3, 3), name)
        if rotations.dim() == 3:
            rotations = rotations.unsqueeze(0).expand(batch, -1, -1, -1)
        require(rotations.dim() == 4 and rotations.shape[0] == batch and rotations.shape[1] >= 1,
                f"{name} must be (B={batch}, Q, 3, 3) or (Q, 3, 3) with Q >= 1, got {tuple(rotations.shape)}")
        require(rotations.dtype == self.input.weight.dtype, f"{name} is {rotations.dtype}, the model is "
                f"{self.input.weight.dtype}; convert it")
        require(bool(torch.isfinite(rotations).all()), f"{name} contains NaN or inf")
        errors, det = so3.orthonormality(rotations)
        err = float(errors.max())
        require(err < 1e-3 and bool((det > 0).all()),
                f"{name} must be rotation matrices (R^T R = I, det 1); max |R^T R - I| = {err:.3g}; "
                "use equigrasp.geometry.so3.project_to_so3")
        return rotations

    # ---------------------------------------------------------------- network
    def _logits(self, vectors: torch.Tensor, invariant: torch.Tensor | None, rotations: torch.Tensor) -> torch.Tensor:
        """Unchecked ``f``: vectors (B, V, 3), rotations (B, Q, 3, 3) -> (B, Q)."""
        v = vectors if self.mix is None else torch.einsum("cv,bvk->bck", self.mix, vectors)  # VN mixing
        u = torch.einsum("bqji,bcj->bqci", rotations, v).flatten(2)  # R^T v, (B, Q, 3C): invariant
        feats = [u]
        m = self.config.fourier_components
        if m:  # eq. 23: sin / cos (2^k pi u), k < m
            freqs = math.pi * 2.0 ** torch.arange(m, dtype=u.dtype, device=u.device)
            x = (u.unsqueeze(-1) * freqs).flatten(-2)
            feats += [torch.sin(x), torch.cos(x)]
        h = self.input(torch.cat(feats, -1))
        if self.input_invariant is not None:
            h = h + self.input_invariant(invariant).unsqueeze(1)
        return self.trunk(h).squeeze(-1)

    def forward(self, vectors: torch.Tensor, invariant: torch.Tensor | None, rotations: torch.Tensor) -> torch.Tensor:
        """Unnormalised log density ``f(xi, R)``: rotations (B, Q, 3, 3) or (Q, 3, 3) -> (B, Q)."""
        invariant = self._check_xi(vectors, invariant)
        return self._logits(vectors, invariant, self._check_rotations(rotations, vectors.shape[0], "rotations"))

    def frame(self, vectors: torch.Tensor) -> torch.Tensor:
        """Equivariant frame ``F(xi)`` (B, 3, 3) in SO(3), ``F(Q xi) = Q F(xi)`` (detached, no gradient).

        Gram-Schmidt of two fixed, generic linear combinations of the vectors, ``a = sum_v w_v x_v``
        and ``b = sum_v u_v x_v``: continuous in xi, so round-off never flips it (a frame chosen by
        argmax over norms would jump between near-tied vectors, e.g. unit directions). Fallbacks
        (degenerate xi: equivariance lost, still a rotation): ``e1 = e_x`` if ``|a| < 1e-12``;
        ``e2`` from the world axis least aligned with ``e1`` if b's part orthogonal to a is below
        ``sqrt(eps) * |b|``.
        """
        v = vectors.detach()
        n = v.shape[1]
        index = torch.arange(n, dtype=v.dtype, device=v.device)
        w = 1.0 + index / n  # positive, distinct
        u = torch.cos(2.399963 * (index + 1.0))  # golden-angle phases: generic signs and sizes
        a, b = (w[None, :, None] * v).sum(1), (u[None, :, None] * v).sum(1)
        eye = torch.eye(3, dtype=v.dtype, device=v.device)
        scale = a.norm(dim=-1)
        e1 = torch.where((scale > _ZERO_NORM)[:, None], a / scale.clamp_min(_ZERO_NORM)[:, None], eye[0])
        perp = b - (b * e1).sum(-1, keepdim=True) * e1
        axis = eye[(e1.abs()).argmin(-1)]  # fallback: world axis least aligned with e1
        axis = axis - (axis * e1).sum(-1, keepdim=True) * e1
        ok = (perp.norm(dim=-1) > torch.finfo(v.dtype).eps ** 0.5 * b.norm(dim=-1)) & (scale > _ZERO_NORM)
        e2 = torch.where(ok[:, None], perp, axis)
        e2 = e2 / e2.norm(dim=-1, keepdim=True)
        return torch.stack([e1, e2, torch.linalg.cross(e1, e2)], dim=-1)

    def grid_logits(self, vectors: torch.Tensor, invariant: torch.Tensor | None,
                    level: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The rotated grid ``F(xi) G_i`` (B, N, 3, 3) and its logits ``f`` (B, N).

        ``level`` overrides ``config.grid_level`` (e.g. a finer grid at evaluation for sharp densities).
        """
        invariant = self._check_xi(vectors, invariant)
        level = self.config.grid_level if level is None else level
        require_int(level, "level", 0, MAX_GRID_LEVEL)
        grid = so3_grid(level, vectors.dtype).to(vectors.device)
        cells = self.frame(vectors).unsqueeze(1) @ grid
        return cells, self._logits(vectors, invariant, cells)

    # ---------------------------------------------------------------- densities
    def log_prob(self, vectors: torch.Tensor, invariant: torch.Tensor | None, rotations: torch.Tensor,
                 level: int | None = None) -> torch.Tensor:
        """``log p(R | xi)`` (B, Q), eq. 22 on the grid ``{F G_i}``; density w.r.t. vol(SO(3)) = pi^2.

        rotations: (B, Q, 3, 3) or shared (Q, 3, 3), object frame. ``sum_i p(F G_i) pi^2 / N = 1``;
        modes much narrower than a cell (radius ~ :func:`jitter_radius`) need a finer ``level``.
        """
        cells, grid_f = self.grid_logits(vectors, invariant, level)
        f = self.forward(vectors, invariant, rotations)
        log_z = torch.logsumexp(grid_f, dim=-1, keepdim=True) + math.log(cell_volume(cells.shape[1]))
        return f - log_z

    def loss(self, vectors: torch.Tensor, invariant: torch.Tensor | None, rotation: torch.Tensor, *,
             generator: torch.Generator) -> torch.Tensor:
        """Mean NLL (eq. 24) of ground truths ``rotation`` (B, 3, 3), object frame.

        ``log p = f(R_gt) - logsumexp_i f(R_i) - log(pi^2 / K)`` over ``{R_gt}`` plus ``K - 1`` uniform
        draws per example (``K = num_queries``; eq. 21/22 with random queries as in IPDF training).
        """
        so3.require_generator(generator, "EquivariantIPDF.loss")
        invariant = self._check_xi(vectors, invariant)
        batch, k = vectors.shape[0], self.config.num_queries
        require(torch.is_tensor(rotation) and tuple(rotation.shape) == (batch, 3, 3),
                f"rotation must be (B, 3, 3) = ({batch}, 3, 3) ground truths, got {tuple(getattr(rotation, 'shape', ()))}")
        gt = self._check_rotations(rotation.unsqueeze(1), batch, "rotation")
        queries = so3.random_rotation((batch, k - 1), generator=generator, dtype=vectors.dtype).to(vectors.device)
        f = self._logits(vectors, invariant, torch.cat([gt, queries], dim=1))
        log_p = f[:, 0] - torch.logsumexp(f, dim=-1) - math.log(SO3_VOLUME / k)
        return -log_p.mean()

    # ---------------------------------------------------------------- sampling
    @torch.no_grad()
    def sample(self, vectors: torch.Tensor, invariant: torch.Tensor | None, n: int, *,
               generator: torch.Generator, level: int | None = None) -> torch.Tensor:
        """``n`` rotations per example, (B, n, 3, 3) object frame.

        A cell ``F G_i`` is drawn with probability ``softmax(f)_i`` (inverse transform: searchsorted
        on the cumulative sum), then right-multiplied by ``exp(w)``, ``w`` Haar-uniform in the ball of
        radius :func:`jitter_radius` (volume = one cell), and projected to SO(3). The samples thus
        follow the grid density smoothed by a cell-sized ball (not quantised to cell centres).
        Draw order from ``generator``: cell uniforms (B, n), directions (B, n, 3), radii (B, n).
        """
        so3.require_generator(generator, "EquivariantIPDF.sample")
        require_int(n, "n")
        cells, f = self.grid_logits(vectors, invariant, level)
        batch, num, dtype, dev = f.shape[0], f.shape[1], f.dtype, f.device
        cdf = torch.cumsum(torch.softmax(f, dim=-1), dim=-1).contiguous()
        draw = dict(generator=generator, dtype=dtype, device=generator.device)
        uniform = torch.rand(batch, n, **draw).to(dev) * cdf[:, -1:]
        idx = torch.searchsorted(cdf, uniform.contiguous(), right=True).clamp_max(num - 1)
        centre = torch.take_along_dim(cells, idx[..., None, None], dim=1)  # (B, n, 3, 3)
        direction = torch.randn(batch, n, 3, **draw).to(dev)
        direction = direction / direction.norm(dim=-1, keepdim=True).clamp_min(1e-30)
        target = torch.rand(batch, n, **draw).to(dev).double()  # fraction of the ball's volume
        r = jitter_radius(num)
        target = target * (r - math.sin(r))
        lo, hi = torch.zeros_like(target), torch.full_like(target, r)
        for _ in range(48):  # bisection on theta - sin(theta) = target (Haar radial law on a ball)
            mid = 0.5 * (lo + hi)
            below = mid - torch.sin(mid) < target
            lo, hi = torch.where(below, mid, lo), torch.where(below, hi, mid)
        theta = (0.5 * (lo + hi)).to(dtype)
        return so3.project_to_so3(centre @ so3.exp(direction * theta.unsqueeze(-1)))

    def mode(self, vectors: torch.Tensor, invariant: torch.Tensor | None, refine_steps: int = 0,
             level: int | None = None) -> torch.Tensor:
        """Most likely rotation (B, 3, 3): the argmax cell (eq. 25's initial guess), refined by
        ``refine_steps`` of gradient ascent on ``f(R exp(w))`` with step halving (never lowers ``f``)."""
        require_int(refine_steps, "refine_steps", 0)
        with torch.no_grad():
            cells, f = self.grid_logits(vectors, invariant, level)
            best_f, best = f.max(-1)
            rot = torch.take_along_dim(cells, best[:, None, None, None], dim=1)[:, 0]
        v = vectors.detach()
        inv = None if invariant is None else invariant.detach()
        step = torch.full_like(best_f, 0.5 * jitter_radius(cells.shape[1]))
        for _ in range(refine_steps):
            w = torch.zeros_like(rot[..., 0], requires_grad=True)
            with torch.enable_grad():
                val = self._logits(v, inv, (rot @ so3.exp(w)).unsqueeze(1))[:, 0]
                (grad,) = torch.autograd.grad(val.sum(), w)
            with torch.no_grad():
                unit = grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-30)
                cand = so3.project_to_so3(rot @ so3.exp(step[:, None] * unit))
                cand_f = self._logits(v, inv, cand.unsqueeze(1))[:, 0]
                better = cand_f > best_f
                rot = torch.where(better[:, None, None], cand, rot)
                best_f = torch.where(better, cand_f, best_f)
                step = torch.where(better, step, 0.5 * step)
        return rot.detach()

"""Isotropic Gaussian on SO(3), IG_SO(3)(mean, eps): density, angle marginal, sampling, score.

Convention (the heat kernel): the density with respect to the normalised Haar measure
(uniform = 1) of a rotation at angle ``omega`` from the mean is

    f(omega; eps) = sum_l (2l + 1) exp(-l (l + 1) eps^2 / 2) sin((l + 1/2) omega) / sin(omega / 2).

This is the heat kernel ``exp(t Laplacian)`` of SO(3) (Laplacian eigenvalues ``-l (l + 1)``) at
``t = eps^2 / 2``, i.e. Brownian motion with generator ``Laplacian / 2`` run for time ``eps^2``.
For small ``eps`` the rotation vector is close to ``N(0, eps^2 I_3)``: ``eps`` is the per-axis
standard deviation in radians, and scales compose as ``eps^2 = eps_1^2 + eps_2^2``.
The angle marginal is ``p(omega) = (1 - cos omega) / pi * f(omega)`` on ``[0, pi]``.

Relation to the papers: Leach et al. 2022 (Eq. 5) write ``exp(-l (l + 1) epsilon^2)``, so this
module's ``eps = sqrt(2) * epsilon_Leach`` (FrameDiff's ``so3_utils`` uses the same
reparameterisation and notes it). GDN writes the second argument as a variance (its
``IG(eps_1) * IG(eps_2) = IG(eps_1 + eps_2)``, ``1 - abar_t``, ``beta_tilde_t``): pass
``eps = sqrt(that variance)``; see :func:`sample_igso3`.

Two exact forms are used, switched at ``eps = 1``:

- ``eps >= 1``: the series above rewritten as a cosine series (16 terms; the first dropped term is
  below 1e-50 there), with no division by ``sin(omega/2)``.
- ``eps < 1``: its Poisson resummation (the "small-scale closed form" of Nikolayev & Savyolov /
  Leach et al.), ``f = e^{t/4} sqrt(pi) / (2 t^{3/2}) / sin(omega/2) * sum_k (-1)^k (omega - 2 pi k)
  exp(-(omega - 2 pi k)^2 / (4 t))``, kept for ``|k| <= 2`` (the first dropped term is below 1e-50).

Both are the same function: at the switch they agree to ~1e-12 in ``log f`` and ~1e-11 in the
score (tested). All evaluation is done in float64 and cast back to the input dtype.
Valid for any ``eps > 0``; at ``eps = 4`` it is uniform to 1e-6. Angles must lie in ``[0, pi]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.so3 import (
    check_last_dims,
    exp,
    require_generator,
    rotation_coefficients,
    safe_norm,
)

EPS_SWITCH = 1.0
_N_SERIES = 16
_KS = (-2, -1, 1, 2)
_TABLE_CHUNK = 64
_OMEGA_FLOOR = 1e-3  # below it the |k| >= 1 corrections (even in omega, < 1e-6 of f) are frozen: error < 1e-11


def _as_eps(eps: torch.Tensor | float, device: torch.device | str | None = None) -> torch.Tensor:
    """float64 tensor of ``eps`` on ``device`` (default: ``eps``'s own device, CPU for a number), checked."""
    if device is None:
        device = eps.device if isinstance(eps, torch.Tensor) else "cpu"
    e = torch.as_tensor(eps, dtype=torch.float64, device=device)
    if not bool(torch.all(torch.isfinite(e) & (e > 0))):
        raise InvalidInputError(f"eps must be finite and > 0 (radians), got {eps}; use e.g. eps=0.1")
    return e


def _as_tensor(x) -> torch.Tensor:
    """``x`` itself if a tensor (keeping its device), else a new CPU tensor."""
    return x if isinstance(x, torch.Tensor) else torch.as_tensor(x, device="cpu")


def _small_parts(omega: torch.Tensor, t: torch.Tensor, with_score: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
    """``(log f, (d log f / d omega) / omega)`` from the Poisson-resummed form, float64, t < 0.5."""
    w = omega.clamp_min(_OMEGA_FLOOR)
    corr = torch.zeros_like(omega)  # R(omega) with f = C(t) * 2 x/sin x * exp(-omega^2/4t) * (1 + R)
    dcorr = torch.zeros_like(omega)
    for k in _KS:
        e = torch.exp(math.pi * k * (w - math.pi * k) / t)  # exponent <= 0 on [0, pi]
        sgn = (-1) ** k
        corr = corr + sgn * (1.0 - 2.0 * math.pi * k / w) * e
        if with_score:
            dcorr = dcorr + sgn * e * (2.0 * math.pi * k / w**2 + (1.0 - 2.0 * math.pi * k / w) * math.pi * k / t)
    (A,) = rotation_coefficients(0.25 * omega * omega, "A")  # sin(x)/x at x = omega/2
    log_f = (t / 4 + 0.5 * math.log(math.pi) - 1.5 * torch.log(t) - torch.log(A) - omega**2 / (4 * t)
             + torch.log1p(corr))
    if not with_score:
        return log_f, None
    (D,) = rotation_coefficients(omega * omega, "D")  # (1/omega - cot(omega/2)/2) / omega
    return log_f, D - 1.0 / (2 * t) + dcorr / ((1.0 + corr) * w)


def _series_parts(omega: torch.Tensor, t: torch.Tensor, with_score: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
    """``(log f, (d log f / d omega) / omega)`` from the cosine series, float64, t >= 0.5."""
    l = torch.arange(_N_SERIES, dtype=torch.float64, device=omega.device)
    terms = (2 * l + 1) * torch.exp(-l * (l + 1) * t[..., None])
    c = terms.flip(-1).cumsum(-1).flip(-1)  # c_m = sum_{l >= m} (2l+1) e_l; f = c_0 + 2 sum c_m cos(m w)
    c = torch.cat([c[..., :1], 2 * c[..., 1:]], dim=-1)
    mw = l * omega[..., None]
    f = (c * torch.cos(mw)).sum(-1)
    if not with_score:
        return torch.log(f), None
    fp_over_w = -(c * l * l * torch.sinc(mw / math.pi)).sum(-1)  # sin(m w)/w = m sinc
    return torch.log(f), fp_over_w / f


def _parts(omega: torch.Tensor, eps: torch.Tensor | float, with_score: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Broadcast, dispatch per element on eps; float64 ``(log f, score / omega or zeros)``."""
    e = _as_eps(eps, omega.device)
    w64, e64 = torch.broadcast_tensors(omega.to(torch.float64), e)
    flat_w, flat_t = w64.reshape(-1), (0.5 * e64 * e64).reshape(-1)
    small = flat_t < 0.5 * EPS_SWITCH**2
    log_f = torch.zeros_like(flat_w)
    ratio = torch.zeros_like(flat_w)
    for mask, fn in ((small, _small_parts), (~small, _series_parts)):
        if bool(mask.any()):
            a, b = fn(flat_w[mask], flat_t[mask], with_score)
            log_f = log_f.index_put((mask,), a)
            if with_score:
                ratio = ratio.index_put((mask,), b)
    return log_f.reshape(w64.shape), ratio.reshape(w64.shape)


def igso3_log_density(omega: torch.Tensor, eps: torch.Tensor | float) -> torch.Tensor:
    """``log f(omega; eps)``: log density w.r.t. normalised Haar measure; omega ``(...)`` in [0, pi]."""
    omega = _as_tensor(omega)
    return _parts(omega, eps, with_score=False)[0].to(omega.dtype if omega.is_floating_point() else torch.float32)


def igso3_density(omega: torch.Tensor, eps: torch.Tensor | float) -> torch.Tensor:
    """``f(omega; eps)`` (see module docstring); ``omega`` and ``eps`` broadcast."""
    return torch.exp(igso3_log_density(omega, eps))


def igso3_angle_pdf(omega: torch.Tensor, eps: torch.Tensor | float) -> torch.Tensor:
    """Angle marginal ``p(omega) = (1 - cos omega) / pi * f(omega; eps)``; integrates to 1 on [0, pi]."""
    omega = _as_tensor(omega)
    return (1.0 - torch.cos(omega)) / math.pi * igso3_density(omega, eps)


def igso3_score(rotvec: torch.Tensor, eps: torch.Tensor | float) -> torch.Tensor:
    """Score ``grad log f`` as a tangent vector ``(..., 3)`` for ``rotvec = log(mean^T R) (..., 3)``.

    Equals ``(d log f / d omega) * rotvec / |rotvec|``; it is the gradient for perturbations
    ``R exp(delta)`` (body frame of ``R``) and, the density being isotropic, also for
    ``mean^T R -> exp(delta) mean^T R``. Smooth at ``rotvec = 0`` (limit ``-rotvec / eps^2``).
    ``eps`` broadcasts with ``(...)``.
    """
    check_last_dims(rotvec, (3,), "rotvec")
    _, ratio = _parts(safe_norm(rotvec), eps, with_score=True)
    return ratio.to(rotvec.dtype)[..., None] * rotvec


@dataclass(frozen=True)
class IGSO3AngleTable:
    """Inverse-CDF tables of the IG_SO(3) angle for a fixed set of scales (e.g. a diffusion schedule).

    ``eps (E,)``; ``omega (E, G)`` grids on ``[0, min(pi, 12 eps)]`` (beyond ``12 eps`` the mass is
    below 1e-30); ``cdf (E, G)`` the cumulative trapezoid of :func:`igso3_angle_pdf`, normalised to
    end at 1. All float64, on one device (that of ``eps``; see :meth:`to`). Build once with
    :meth:`build` (about 0.5 ms per scale at G = 1024) and draw with :meth:`sample_angle` /
    :meth:`sample_rotvec` by scale index.
    """

    eps: torch.Tensor
    omega: torch.Tensor
    cdf: torch.Tensor

    @classmethod
    def build(
        cls, eps: torch.Tensor | float, num_grid: int = 1024, device: torch.device | str | None = None
    ) -> IGSO3AngleTable:
        """Tables for the scales ``eps`` (any shape, flattened to ``(E,)``), on ``device``
        (default: ``eps``'s device, CPU for a Python float)."""
        e = _as_eps(eps, device).reshape(-1)
        if num_grid < 16:
            raise InvalidInputError(f"num_grid must be >= 16, got {num_grid}; the default 1024 is accurate")
        grid = torch.linspace(0.0, 1.0, num_grid, dtype=torch.float64, device=e.device)
        omegas, cdfs = [], []
        for chunk in e.split(_TABLE_CHUNK):  # keeps the (chunk, G) temporaries in cache
            omega = torch.clamp(12.0 * chunk, max=math.pi)[:, None] * grid
            pdf = igso3_angle_pdf(omega, chunk[:, None])
            steps = 0.5 * (pdf[:, 1:] + pdf[:, :-1]) * (omega[:, 1:] - omega[:, :-1])
            cdf = torch.cat([torch.zeros_like(pdf[:, :1]), steps.cumsum(-1)], dim=-1)
            omegas.append(omega)
            cdfs.append(cdf / cdf[:, -1:])
        return cls(e, torch.cat(omegas), torch.cat(cdfs))

    @property
    def device(self) -> torch.device:
        return self.cdf.device

    def to(self, device: torch.device | str) -> IGSO3AngleTable:
        """The same tables on ``device``."""
        return IGSO3AngleTable(self.eps.to(device), self.omega.to(device), self.cdf.to(device))

    def sample_angle(self, index: torch.Tensor, *, generator: torch.Generator) -> torch.Tensor:
        """Angles (float64, shape of ``index``, on the table's device) for the scales ``eps[index]``.

        Linear inverse CDF. The uniforms are drawn on ``generator``'s device and moved to the
        table's, so a CPU generator serves a CUDA table (and vice versa).
        """
        require_generator(generator, "IGSO3AngleTable.sample_angle")
        E, G = self.cdf.shape
        index = _as_tensor(index)
        shape = index.shape
        idx = index.to(device=self.device, dtype=torch.long).reshape(-1)
        # all tables in one sorted array: row r occupies [2r, 2r + 1], so one searchsorted serves all
        offset = 2.0 * torch.arange(E, dtype=torch.float64, device=self.device)
        flat_cdf, flat_w = (self.cdf + offset[:, None]).reshape(-1), self.omega.reshape(-1)
        u = _uniform(idx.shape, generator, self.device) + offset[idx]
        start = idx * G
        j = (torch.searchsorted(flat_cdf, u) - start).clamp(1, G - 1) + start
        c0, c1 = flat_cdf[j - 1], flat_cdf[j]
        frac = ((u - c0) / (c1 - c0).clamp_min(1e-300)).clamp(0.0, 1.0)
        return (flat_w[j - 1] + frac * (flat_w[j] - flat_w[j - 1])).reshape(shape)

    def sample_rotvec(
        self, index: torch.Tensor, *, generator: torch.Generator, dtype: torch.dtype = torch.float32
    ) -> torch.Tensor:
        """Rotation vectors ``(*index.shape, 3)`` of IG_SO(3)(I, eps[index]) on the table's device:
        angle times a uniform axis."""
        omega = self.sample_angle(index, generator=generator)
        axis = torch.randn(*omega.shape, 3, generator=generator, dtype=torch.float64, device=generator.device)
        axis = axis.to(self.device)
        axis = axis / axis.norm(dim=-1, keepdim=True).clamp_min(1e-300)
        return (omega[..., None] * axis).to(dtype)


def _uniform(shape: torch.Size, generator: torch.Generator, device: torch.device) -> torch.Tensor:
    """float64 U[0, 1) of ``shape`` drawn on the generator's device, returned on ``device``."""
    return torch.rand(shape, generator=generator, dtype=torch.float64, device=generator.device).to(device)


def _placement(
    eps: torch.Tensor | float, generator: torch.Generator, dtype: torch.dtype | None,
    mean: torch.Tensor | None = None,
) -> tuple[torch.device, torch.dtype]:
    """Output device and dtype: those of ``mean``, else of a tensor ``eps``, else the generator's
    device and torch's default dtype; an explicit ``dtype`` wins."""
    if mean is not None:
        device, like = mean.device, mean.dtype
    elif isinstance(eps, torch.Tensor):
        device, like = eps.device, eps.dtype if eps.is_floating_point() else torch.get_default_dtype()
    else:
        device, like = generator.device, torch.get_default_dtype()
    return device, like if dtype is None else dtype


def _table_and_index(eps: torch.Tensor | float, shape: tuple[int, ...], num_grid: int, device: torch.device):
    e = torch.broadcast_to(_as_eps(eps, device), tuple(shape))
    uniq, inverse = torch.unique(e.reshape(-1), return_inverse=True)
    return IGSO3AngleTable.build(uniq, num_grid), inverse.reshape(e.shape)


def sample_igso3_angle(
    eps: torch.Tensor | float, shape: tuple[int, ...], *, generator: torch.Generator,
    dtype: torch.dtype | None = None, num_grid: int = 1024,
) -> torch.Tensor:
    """Angles ``(*shape)`` by inverse CDF; one table per distinct eps (``eps`` broadcasts to ``shape``).

    Device and dtype follow ``eps`` when it is a tensor (else the generator's device and torch's
    default dtype); ``dtype`` overrides. ``eps`` is the per-axis standard deviation (module docstring).
    """
    require_generator(generator, "sample_igso3_angle")
    device, dtype = _placement(eps, generator, dtype)
    table, index = _table_and_index(eps, shape, num_grid, device)
    return table.sample_angle(index, generator=generator).to(dtype)


def sample_igso3_rotvec(
    eps: torch.Tensor | float, shape: tuple[int, ...], *, generator: torch.Generator,
    dtype: torch.dtype | None = None, num_grid: int = 1024,
) -> torch.Tensor:
    """Rotation vectors ``(*shape, 3)`` of IG_SO(3)(I, eps); ``eps`` broadcasts to ``shape``.

    Device and dtype as in :func:`sample_igso3_angle`.
    """
    require_generator(generator, "sample_igso3_rotvec")
    device, dtype = _placement(eps, generator, dtype)
    table, index = _table_and_index(eps, shape, num_grid, device)
    return table.sample_rotvec(index, generator=generator, dtype=dtype)


def sample_igso3(
    eps: torch.Tensor | float, shape: tuple[int, ...], *, generator: torch.Generator,
    mean: torch.Tensor | None = None, dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """Rotations ``(*shape, 3, 3)`` from IG_SO(3)(mean, eps), ``R = mean @ exp(rotvec)``.

    ``eps`` is the per-axis standard deviation of the rotation vector for small scales (module
    docstring), **not** a variance. GDN (``shared/papers/gdn.md``) writes the second argument of
    IG_SO(3) as a variance: the forward marginal ``q(x_t | x_0) = IG(lambda(sqrt(abar_t), x_0),
    1 - abar_t)`` (its Sec. 2.2.2), the reverse step ``IG(mu_tilde, beta_tilde_t)`` (its Algorithm 4)
    and the additive composition ``IG(eps_1) * IG(eps_2) = IG(eps_1 + eps_2)``; only its Algorithm 3
    writes the square root, ``IG(I, sqrt(1 - abar_t))``, and then divides ``log R`` by
    ``sqrt(1 - abar_t)`` to get unit noise. So a GDN sampler passes ``eps = sqrt(1 - abar_t)`` for
    the forward marginal and ``eps = sqrt(beta_tilde_t)`` for a reverse step: ``eps = sqrt(variance)``.

    ``mean (..., 3, 3)`` broadcasts with ``shape`` (default identity); ``eps`` broadcasts to ``shape``.
    Isotropy makes ``mean @ noise`` and ``noise @ mean`` the same distribution. The result lies on
    ``mean``'s device with its dtype (else as in :func:`sample_igso3_angle`); ``dtype`` overrides.
    The draws are made on ``generator``'s device and moved.
    """
    require_generator(generator, "sample_igso3")
    if mean is not None:
        check_last_dims(mean, (3, 3), "mean")
    device, dtype = _placement(eps, generator, dtype, mean)
    table, index = _table_and_index(eps, shape, 1024, device)
    noise = exp(table.sample_rotvec(index, generator=generator, dtype=torch.float64)).to(dtype)
    return noise if mean is None else mean.to(dtype) @ noise

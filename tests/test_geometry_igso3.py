"""IG_SO(3): density vs the raw series, seamless branch switch, normalisation, samples vs density, score."""

import math

import numpy as np
import pytest
import torch
from scipy import integrate, stats

from equigrasp.errors import InvalidInputError
from equigrasp.geometry import igso3, so3

F64 = torch.float64


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def _log_series_mp(omega, eps):
    """log of the defining series in 90-digit arithmetic, summed until terms drop below 1e-90."""
    mpmath = pytest.importorskip("mpmath")
    mpmath.mp.dps = 90
    t = mpmath.mpf(eps) ** 2 / 2
    n_terms = int(math.sqrt(90 * math.log(10) / float(t))) + 3
    w = mpmath.mpf(omega)
    total = mpmath.fsum((2 * l + 1) * mpmath.exp(-l * (l + 1) * t) * mpmath.sin((l + 0.5) * w) for l in range(n_terms))
    return float(mpmath.log(total / mpmath.sin(w / 2)))


@pytest.mark.parametrize("eps", [0.05, 0.1, 0.3, 0.7, 0.99, 1.0, 1.5, 3.0])
def test_density_equals_defining_series(eps):
    omega = np.concatenate([[1e-4], np.linspace(0.01, math.pi, 25)])
    omega = omega[omega**2 / (2 * eps**2) < 120]  # f > ~1e-50, where 90 digits resolve the cancellation
    ref = np.array([_log_series_mp(w, eps) for w in omega])
    ours = igso3.igso3_log_density(torch.tensor(omega), eps).numpy()
    assert np.abs(ours - ref).max() < 1e-10  # relative error of the density


def test_branches_agree_around_switch():
    omega = torch.linspace(0.0, math.pi, 2001, dtype=F64)
    for eps in [0.8, 0.9, 1.0, 1.1, 1.25]:
        t = torch.full_like(omega, eps**2 / 2)
        small, series = igso3._small_parts(omega, t, True), igso3._series_parts(omega, t, True)
        assert (small[0] - series[0]).abs().max() < 1e-9
        assert (small[1] - series[1]).abs().max() < 1e-8
    below = igso3.igso3_log_density(omega, igso3.EPS_SWITCH * (1 - 1e-12))
    above = igso3.igso3_log_density(omega, igso3.EPS_SWITCH * (1 + 1e-12))
    assert (below - above).abs().max() < 1e-10


@pytest.mark.parametrize("eps", [0.01, 0.05, 0.2, 0.9999, 1.0, 2.0, 4.0, 10.0])
def test_angle_marginal_integrates_to_one(eps):
    pdf = lambda w: igso3.igso3_angle_pdf(torch.tensor(w, dtype=F64), eps).item()  # noqa: E731
    total, _ = integrate.quad(pdf, 0.0, math.pi, points=[min(eps, 1.0), min(3 * eps, 3.0)], limit=200)
    assert abs(total - 1.0) < 1e-8


def test_large_eps_is_uniform_and_small_eps_is_gaussian():
    omega = torch.linspace(0, math.pi, 50, dtype=F64)
    assert (igso3.igso3_density(omega, 4.0) - 1).abs().max() < 1.1e-6  # 9 exp(-16) from l = 1
    # small eps: rotation vector ~ N(0, eps^2 I), density ~ (2 pi eps^2)^{-3/2} exp(-w^2/2eps^2) / haar
    eps = 0.01
    w = torch.linspace(1e-4, 4 * eps, 50, dtype=F64)
    gauss = (2 * math.pi * eps**2) ** -1.5 * torch.exp(-(w**2) / (2 * eps**2))
    haar = (1 - torch.cos(w)) / (math.pi * 4 * math.pi * w**2)  # Haar density in rotation-vector coordinates
    torch.testing.assert_close(igso3.igso3_density(w, eps) * haar, gauss, rtol=1e-3, atol=0)


def _analytic_cdf(eps):
    grid = np.linspace(0.0, min(math.pi, 14 * eps), 20001)
    cdf = integrate.cumulative_simpson(igso3.igso3_angle_pdf(torch.tensor(grid), eps).numpy(), x=grid, initial=0)
    return lambda x: np.interp(x, grid, cdf)


@pytest.mark.parametrize("eps", [0.01, 0.05, 0.3, 1.0, 2.0, 4.0])
def test_sampled_angles_match_marginal(eps):
    angles = igso3.sample_igso3_angle(eps, (20000,), generator=_gen(1))
    assert stats.kstest(angles.numpy(), _analytic_cdf(eps)).pvalue > 1e-3
    hist, edges = np.histogram(angles.numpy(), bins=20, range=(0, min(math.pi, 6 * eps)))
    expected = 20000 * np.diff(_analytic_cdf(eps)(edges))
    ok = expected > 5
    chi2 = ((hist[ok] - expected[ok]) ** 2 / expected[ok]).sum()
    assert stats.chi2.sf(chi2, ok.sum() - 1) > 1e-3


def test_small_eps_rotvec_std_and_axis_uniformity():
    rv = igso3.sample_igso3_rotvec(0.02, (40000,), generator=_gen(2), dtype=F64)
    assert (rv.std(0) / 0.02 - 1).abs().max() < 0.02
    axis = rv / rv.norm(dim=-1, keepdim=True)
    assert axis.mean(0).abs().max() < 0.02


def test_sample_with_mean_and_table_indices():
    mean = so3.random_rotation(1, generator=_gen(3), dtype=F64)
    R = igso3.sample_igso3(0.4, (20000,), generator=_gen(4), mean=mean, dtype=F64)
    angles = so3.geodesic_distance(mean, R)
    assert stats.kstest(angles.numpy(), _analytic_cdf(0.4)).pvalue > 1e-3
    table = igso3.IGSO3AngleTable.build(torch.tensor([0.05, 0.5, 2.0]))
    index = torch.tensor([0, 1, 2]).repeat(10000)
    w = table.sample_angle(index, generator=_gen(5))
    for i, eps in enumerate([0.05, 0.5, 2.0]):
        assert stats.kstest(w[index == i].numpy(), _analytic_cdf(eps)).pvalue > 1e-3
    assert igso3.sample_igso3(torch.tensor([[0.1], [1.0]]), (2, 5), generator=_gen(6)).shape == (2, 5, 3, 3)


@pytest.mark.parametrize("eps", [0.05, 0.5, 0.999, 1.0, 2.0])
def test_score_matches_finite_difference_of_log_density(eps):
    phi = torch.cat([torch.randn(6, 3, generator=_gen(7), dtype=F64) * min(eps, 1.0),
                     torch.tensor([[1e-4, 0, 0], [0.0, 2.9, 0.5]], dtype=F64)])
    score = igso3.igso3_score(phi, eps)
    R, h = so3.exp(phi), 1e-6
    fd = torch.zeros_like(phi)
    for i in range(3):
        e = torch.zeros(3, dtype=F64)
        e[i] = h
        up = igso3.igso3_log_density(so3.log(R @ so3.exp(e)).norm(dim=-1), eps)
        down = igso3.igso3_log_density(so3.log(R @ so3.exp(-e)).norm(dim=-1), eps)
        fd[:, i] = (up - down) / (2 * h)
    torch.testing.assert_close(score, fd, rtol=1e-5, atol=1e-6)


def test_score_limits_and_autograd():
    torch.testing.assert_close(igso3.igso3_score(torch.zeros(3, dtype=F64), 0.3), torch.zeros(3, dtype=F64))
    phi = torch.tensor([1e-3, -2e-3, 5e-4], dtype=F64)
    torch.testing.assert_close(igso3.igso3_score(phi, 0.01), -phi / 0.01**2, rtol=1e-3, atol=0)
    omega = torch.tensor([0.01, 0.5, 1.5, 3.0], dtype=F64, requires_grad=True)
    eps = torch.tensor([0.05, 0.3, 1.0, 3.0], dtype=F64)
    assert torch.autograd.gradcheck(lambda w: igso3.igso3_log_density(w, eps), (omega,))


def test_invalid_eps_raises():
    with pytest.raises(InvalidInputError, match="eps"):
        igso3.igso3_density(torch.tensor([0.1]), 0.0)
    with pytest.raises(InvalidInputError, match="eps"):
        igso3.sample_igso3(float("nan"), (3,), generator=_gen())


@pytest.mark.parametrize("draw", [
    lambda g: igso3.sample_igso3(0.3, (4,), generator=g),
    lambda g: igso3.sample_igso3_rotvec(0.3, (4,), generator=g),
    lambda g: igso3.sample_igso3_angle(0.3, (4,), generator=g),
    lambda g: igso3.IGSO3AngleTable.build(0.3).sample_angle(torch.zeros(4, dtype=torch.long), generator=g),
    lambda g: igso3.IGSO3AngleTable.build(0.3).sample_rotvec(torch.zeros(4, dtype=torch.long), generator=g),
])
def test_samplers_require_an_explicit_generator(draw):
    torch.manual_seed(0)
    with pytest.raises(InvalidInputError, match="generator"):
        draw(None)
    assert torch.equal(draw(_gen(9)), draw(_gen(9)))


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_samplers_follow_the_input_dtype_and_device(dtype):
    """Output dtype/device follow ``mean`` / ``eps``; nothing is made on torch's default device.

    Under ``torch.device("meta")`` every factory call that omits ``device=`` makes a meta tensor,
    which then fails to mix with the CPU inputs or comes out on meta: so passing this on the CPU
    shows that every tensor is placed from the inputs (what a CUDA eps or mean needs).
    """
    eps = torch.tensor([0.05, 0.5, 2.0], dtype=dtype)
    mean = so3.random_rotation(3, generator=_gen(1), dtype=dtype)
    reference = igso3.sample_igso3(eps, (3,), generator=_gen(2), mean=mean)
    with torch.device("meta"):
        R = igso3.sample_igso3(eps, (3,), generator=_gen(2), mean=mean)
        rv = igso3.sample_igso3_rotvec(eps, (2, 3), generator=_gen(3))
        w = igso3.sample_igso3_angle(eps, (3,), generator=_gen(4))
        R_float_eps = igso3.sample_igso3(0.2, (3,), generator=_gen(5), mean=mean)
        table = igso3.IGSO3AngleTable.build(eps)
        density = igso3.igso3_log_density(torch.tensor([0.1, 1.0], dtype=dtype, device="cpu"), 0.3)
        score = igso3.igso3_score(rv, 0.3)
    assert torch.equal(R, reference)
    for x in (R, rv, w, R_float_eps, density, score):
        assert x.device.type == "cpu" and x.dtype == dtype
    assert R.shape == (3, 3, 3) and rv.shape == (2, 3, 3) and w.shape == (3,)
    assert table.cdf.device.type == "cpu" and table.to("cpu").omega.dtype == F64
    assert igso3.sample_igso3(eps, (3,), generator=_gen(2), mean=mean, dtype=F64).dtype == F64
    # a Python float eps without mean: the generator's device and torch's default dtype
    assert igso3.sample_igso3(0.2, (3,), generator=_gen(6)).dtype == torch.get_default_dtype()


def test_small_eps_is_the_per_axis_std_so_gdn_variance_maps_through_sqrt():
    """GDN's IG(I, 1 - abar_t) has variance 1 - abar_t per axis: eps = sqrt(1 - abar_t)."""
    variance = 0.01
    rv = igso3.sample_igso3_rotvec(math.sqrt(variance), (40000,), generator=_gen(8), dtype=F64)
    assert abs(rv.var(0).mean().item() / variance - 1) < 0.02

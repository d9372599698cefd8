"""Noise schedule and the DDPM / DDIM / DPM-Solver++ samplers (equigrasp.models.diffusion).

The samplers are cross-checked step by step against diffusers' schedulers configured identically
(GeoDexGrasp, Table 7: T = 100, linear betas in [1e-4, 0.01], epsilon prediction), fed the same
fixed "model" output; diffusers keeps its tables in float32, hence the 1e-5 tolerances.
"""

from __future__ import annotations

import math

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.models.diffusion import (
    DDIMSampler,
    DDPMSampler,
    DPMSolverPlusPlus,
    NoiseSchedule,
    sample_loop,
)

# diffusers' DPMSolverMultistepScheduler.set_timesteps trips a numpy-2 DeprecationWarning in its own code
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation doesn't accept a copy:DeprecationWarning")

T, BETA_START, BETA_END = 100, 1e-4, 0.01
TOL = dict(atol=1e-5, rtol=1e-5)  # DPM-Solver++: diffusers solves in float32
TOL64 = dict(atol=1e-10, rtol=1e-10)  # DDPM / DDIM with float64 tables on both sides


def fixed_eps(x: torch.Tensor, t) -> torch.Tensor:
    """A deterministic stand-in for a noise-prediction network: eps(x, t) = 0.3 x + 0.1 sin(t + d)."""
    d = torch.arange(x.shape[-1], dtype=x.dtype)
    return 0.3 * x + 0.1 * torch.sin(float(t) + d)


def _diffusers_kwargs() -> dict:
    return dict(
        num_train_timesteps=T, beta_schedule="linear", beta_start=BETA_START, beta_end=BETA_END,
        prediction_type="epsilon",
    )


def _float64_tables(theirs, schedule: NoiseSchedule):
    """Give a diffusers DDPM/DDIM scheduler our float64 abar table (its own is float32), so the
    cross-check compares the update rules at double precision; the tables themselves are
    compared in test_schedule_tables_match_diffusers."""
    theirs.alphas_cumprod = schedule.alphas_cumprod.clone()
    theirs.one = torch.tensor(1.0, dtype=torch.float64)
    theirs.final_alpha_cumprod = torch.tensor(1.0, dtype=torch.float64)
    return theirs


def _run_pair(ours, theirs, x: torch.Tensor, seed: int = 0, their_kwargs: dict | None = None):
    """Step both samplers over ours.timesteps from the same x; yield (t, ours_out, theirs_out) per step."""
    xa, xb = x.clone(), x.clone()
    ga, gb = torch.Generator().manual_seed(seed), torch.Generator().manual_seed(seed)
    for t in ours.timesteps.tolist():
        a = ours.step(fixed_eps(xa, t), t, xa, generator=ga)
        b = theirs.step(fixed_eps(xb, t), t, xb, generator=gb, **(their_kwargs or {}))
        xa, xb = a.prev_sample, b.prev_sample
        yield t, a, b


# ---- schedule ---------------------------------------------------------------------------------


@pytest.mark.parametrize("kind,theirs", [("linear", "linear"), ("scaled_linear", "scaled_linear"),
                                         ("cosine", "squaredcos_cap_v2")])
def test_schedule_tables_match_diffusers(kind, theirs):
    diffusers = pytest.importorskip("diffusers")
    ref = diffusers.DDPMScheduler(num_train_timesteps=T, beta_start=BETA_START, beta_end=BETA_END, beta_schedule=theirs)
    sched = NoiseSchedule(kind=kind)
    assert sched.betas.dtype == torch.float64 and sched.betas.shape == (T,)
    torch.testing.assert_close(sched.betas, ref.betas.double(), atol=1e-7, rtol=1e-5)
    torch.testing.assert_close(sched.alphas_cumprod, ref.alphas_cumprod.double(), atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(sched.alphas_cumprod, torch.cumprod(1 - sched.betas, 0), atol=0, rtol=1e-14)


def test_linear_schedule_endpoints_and_helpers():
    s = NoiseSchedule()
    assert float(s.betas[0]) == pytest.approx(1e-4, rel=1e-12)
    assert float(s.betas[-1]) == pytest.approx(0.01, rel=1e-12)
    abar = float(s.alphas_cumprod[42])
    assert s.alpha_bar(42) == abar and s.alpha_bar(-1) == 1.0
    alpha, sigma = s.alpha_sigma(42)
    assert alpha**2 + sigma**2 == pytest.approx(1.0, abs=1e-15)
    assert s.snr(42) == pytest.approx(abar / (1 - abar), rel=1e-12)
    assert s.lambda_(42) == pytest.approx(0.5 * math.log(s.snr(42)), rel=1e-12)
    assert s.lambda_(-1) == math.inf and s.snr(-1) == math.inf
    lam = [s.lambda_(t) for t in range(T)]
    assert all(a > b for a, b in zip(lam, lam[1:], strict=False)), "lambda must decrease with t"


def test_add_noise_statistics():
    s, n = NoiseSchedule(), 200_000
    g = torch.Generator().manual_seed(0)
    for t in (0, 37, 99):
        x0 = torch.full((n, 2), 0.7, dtype=torch.float64)
        noise = torch.randn(n, 2, generator=g, dtype=torch.float64)
        x_t = s.add_noise(x0, noise, torch.full((n,), t))
        abar = s.alpha_bar(t)
        assert x_t.mean().item() == pytest.approx(math.sqrt(abar) * 0.7, abs=5e-3)
        assert x_t.var().item() == pytest.approx(1 - abar, rel=1e-2)
        # unit-variance data stays unit-variance (variance preserving)
        x0 = torch.randn(n, 2, generator=g, dtype=torch.float64)
        assert s.add_noise(x0, noise, t).var().item() == pytest.approx(1.0, rel=1e-2)


def test_predict_x0_inverts_add_noise():
    s, g = NoiseSchedule(), torch.Generator().manual_seed(1)
    x0 = torch.randn(64, 5, 3, generator=g, dtype=torch.float64)
    noise = torch.randn(64, 5, 3, generator=g, dtype=torch.float64)
    t = s.sample_timesteps(64, g)
    x_t = s.add_noise(x0, noise, t)
    torch.testing.assert_close(s.predict_x0(x_t, noise, t), x0, atol=1e-12, rtol=0)
    torch.testing.assert_close(s.predict_eps(x_t, x0, t), noise, atol=1e-12, rtol=0)
    assert not torch.allclose(x_t, x0)


def test_sample_timesteps_range_and_determinism():
    s = NoiseSchedule()
    t = s.sample_timesteps(5000, torch.Generator().manual_seed(3))
    assert t.dtype == torch.long and t.shape == (5000,)
    assert set(t.tolist()) == set(range(T))
    assert torch.equal(t, s.sample_timesteps(5000, torch.Generator().manual_seed(3)))
    with pytest.raises(InvalidInputError, match="generator"):
        s.sample_timesteps(4, None)


# ---- cross-checks against diffusers -----------------------------------------------------------


@pytest.mark.parametrize("n", [10, 100])
@pytest.mark.parametrize("spacing", ["leading", "trailing"])
@pytest.mark.parametrize("variance_type", ["fixed_small", "fixed_large"])
def test_ddpm_matches_diffusers(n, spacing, variance_type):
    diffusers = pytest.importorskip("diffusers")
    theirs = diffusers.DDPMScheduler(**_diffusers_kwargs(), clip_sample=False, variance_type=variance_type,
                                     timestep_spacing=spacing)
    ours = DDPMSampler(NoiseSchedule(), variance_type=variance_type, timestep_spacing=spacing)
    _float64_tables(theirs, ours.schedule)
    ours.set_timesteps(n)
    theirs.set_timesteps(n)
    assert ours.timesteps.dtype == torch.long and torch.equal(ours.timesteps, theirs.timesteps)
    x = torch.randn(8, 4, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    steps = list(_run_pair(ours, theirs, x, seed=11))  # same seed: diffusers draws z the same way
    for _, a, b in steps[:-1]:
        torch.testing.assert_close(a.pred_original_sample, b.pred_original_sample, **TOL64)
        torch.testing.assert_close(a.prev_sample, b.prev_sample, **TOL64)
    # Last step (to the clean end): ours adds no noise. diffusers adds sqrt(var) z whenever t > 0,
    # which "trailing" spacing (last t = 9) triggers: var = beta-tilde clamped to 1e-20 for
    # fixed_small, but the whole effective beta 1 - abar_9 for fixed_large.
    t_last, a, b = steps[-1]
    torch.testing.assert_close(a.pred_original_sample, b.pred_original_sample, **TOL64)
    g = torch.Generator().manual_seed(11)
    z_last = [torch.randn(x.shape, generator=g, dtype=x.dtype) for _ in steps][-1]
    if t_last == 0:
        var = 0.0
    else:
        var = 1e-20 if variance_type == "fixed_small" else 1.0 - ours.schedule.alpha_bar(t_last)
    torch.testing.assert_close(b.prev_sample - a.prev_sample, math.sqrt(var) * z_last, **TOL64)
    torch.testing.assert_close(a.prev_sample, a.pred_original_sample, **TOL64)  # posterior mean at abar = 1 is x0


@pytest.mark.parametrize("n", [10, 100])
@pytest.mark.parametrize("spacing", ["leading", "trailing"])
@pytest.mark.parametrize("eta", [0.0, 0.7])
def test_ddim_matches_diffusers(n, spacing, eta):
    diffusers = pytest.importorskip("diffusers")
    theirs = diffusers.DDIMScheduler(**_diffusers_kwargs(), clip_sample=False, set_alpha_to_one=True,
                                     timestep_spacing=spacing)
    ours = DDIMSampler(NoiseSchedule(), eta=eta, timestep_spacing=spacing)
    _float64_tables(theirs, ours.schedule)
    ours.set_timesteps(n)
    theirs.set_timesteps(n)
    assert torch.equal(ours.timesteps, theirs.timesteps)
    x = torch.randn(8, 4, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    for _, a, b in _run_pair(ours, theirs, x, seed=12, their_kwargs=dict(eta=eta)):
        torch.testing.assert_close(a.pred_original_sample, b.pred_original_sample, **TOL64)
        torch.testing.assert_close(a.prev_sample, b.prev_sample, **TOL64)


@pytest.mark.parametrize("n", [10, 100])
@pytest.mark.parametrize("spacing", ["leading", "trailing"])
@pytest.mark.parametrize("order", [1, 2])
def test_dpm_solver_matches_diffusers(n, spacing, order):
    diffusers = pytest.importorskip("diffusers")
    ours = DPMSolverPlusPlus(NoiseSchedule(), order=order, timestep_spacing=spacing)
    ours.set_timesteps(n)
    if spacing == "trailing":
        theirs = diffusers.DPMSolverMultistepScheduler(**_diffusers_kwargs(), algorithm_type="dpmsolver++",
                                                       solver_order=order, timestep_spacing="trailing")
        theirs.set_timesteps(n)
        assert torch.equal(ours.timesteps, theirs.timesteps)
    else:  # diffusers' DPM-Solver "leading" is T // (n + 1) based; give it our (DDPM/DDIM) timesteps
        theirs = diffusers.DPMSolverMultistepScheduler(**_diffusers_kwargs(), algorithm_type="dpmsolver++",
                                                       solver_order=order)
        theirs.set_timesteps(timesteps=ours.timesteps.tolist())
    x = torch.randn(8, 4, generator=torch.Generator().manual_seed(7))  # diffusers solves in float32
    steps = list(_run_pair(ours, theirs, x))
    for _, a, b in steps:
        torch.testing.assert_close(a.prev_sample, b.prev_sample, **TOL)
    assert torch.equal(steps[-1][1].prev_sample, steps[-1][1].pred_original_sample)  # last step lands on x0


@pytest.mark.parametrize("n", [10, 100])
@pytest.mark.parametrize("spacing", ["leading", "trailing"])
def test_dpm_solver_order1_equals_ddim_eta0(n, spacing):
    s = NoiseSchedule()
    dpm, ddim = DPMSolverPlusPlus(s, order=1, timestep_spacing=spacing), DDIMSampler(s, timestep_spacing=spacing)
    dpm.set_timesteps(n)
    ddim.set_timesteps(n)
    x = torch.randn(16, 3, generator=torch.Generator().manual_seed(8), dtype=torch.float64)
    for _, a, b in _run_pair(dpm, ddim, x):
        torch.testing.assert_close(a.prev_sample, b.prev_sample, atol=1e-12, rtol=1e-12)
        torch.testing.assert_close(a.pred_original_sample, b.pred_original_sample, atol=1e-12, rtol=1e-12)
    # ... while order 2 is a different (second-order) update
    dpm2 = DPMSolverPlusPlus(s, order=2, timestep_spacing=spacing)
    dpm2.set_timesteps(n)
    _, a, b = list(_run_pair(dpm2, ddim, x))[-1]
    assert (a.prev_sample - b.prev_sample).abs().max() > 1e-4


# ---- end to end on a Gaussian target with the analytic score ----------------------------------

MU = torch.tensor([0.5, -1.0, 0.2], dtype=torch.float64)
SD = torch.tensor([0.6, 0.3, 1.5], dtype=torch.float64)


def _gaussian_eps(schedule: NoiseSchedule):
    """Exact E[eps | x_t] for data x_0 ~ N(MU, diag(SD^2)): sqrt(1-abar)(x - sqrt(abar) MU) / (abar SD^2 + 1 - abar)."""

    def eps(x, t, cond=None):
        abar = schedule.alpha_bar(int(t[0]))
        return math.sqrt(1 - abar) * (x - math.sqrt(abar) * MU) / (abar * SD**2 + 1 - abar)

    return eps


# std tolerances are the solvers' discretisation error on this target plus ~3 sigma of sampling
# noise (n = 8000): "leading" 10-step grids put a large log-SNR jump on the last steps, where
# DDIM / DPM-Solver++(1) under-shoot the std by ~8 % and DPM-Solver++(2) over-shoots by ~12 %.
@pytest.mark.parametrize("make,n,std_tol", [
    (lambda s: DDPMSampler(s), 100, 0.05),
    (lambda s: DDIMSampler(s), 10, 0.12),
    (lambda s: DPMSolverPlusPlus(s, order=1), 10, 0.12),
    (lambda s: DPMSolverPlusPlus(s, order=2), 10, 0.16),
    (lambda s: DPMSolverPlusPlus(s, order=2, timestep_spacing="trailing"), 10, 0.04),
], ids=["ddpm100", "ddim10", "dpm1-10", "dpm2-10", "dpm2-10-trailing"])
def test_sampling_recovers_gaussian_target(make, n, std_tol):
    s = NoiseSchedule()
    sampler = make(s)
    sampler.set_timesteps(n)
    g = torch.Generator().manual_seed(21)
    abar = s.alpha_bar(int(sampler.timesteps[0]))  # start from the exact marginal at the first timestep
    x_init = math.sqrt(abar) * MU + torch.sqrt(abar * SD**2 + 1 - abar) * torch.randn(8000, 3, generator=g,
                                                                                        dtype=torch.float64)
    out = sample_loop(_gaussian_eps(s), sampler, (8000, 3), g, init_sample=x_init)
    torch.testing.assert_close(out.mean(0), MU, atol=0.06, rtol=0)
    assert ((out.std(0) / SD - 1).abs() < std_tol).all(), (out.std(0) / SD - 1)
    assert (out.std(0) / SD).min() > 0.5  # sanity: far from the x_init spread (abar SD^2 + 1 - abar)


# ---- loop, guidance, determinism ----------------------------------------------------------------


@pytest.mark.parametrize("make", [lambda s: DDPMSampler(s), lambda s: DDIMSampler(s, eta=0.5),
                                  lambda s: DPMSolverPlusPlus(s, order=2)], ids=["ddpm", "ddim-eta", "dpm2"])
def test_sample_loop_deterministic_under_generator(make):
    sampler = make(NoiseSchedule())
    sampler.set_timesteps(10)

    def model(x, t, cond):
        return fixed_eps(x, int(t[0])) + cond

    a = sample_loop(model, sampler, (4, 3), torch.Generator().manual_seed(0), cond=0.1)
    b = sample_loop(model, sampler, (4, 3), torch.Generator().manual_seed(0), cond=0.1)  # history reset
    c = sample_loop(model, sampler, (4, 3), torch.Generator().manual_seed(1), cond=0.1)
    assert a.shape == (4, 3) and a.dtype == torch.float32 and torch.isfinite(a).all()
    assert torch.equal(a, b) and not torch.allclose(a, c)


def test_set_timesteps_resets_solver_history():
    s = NoiseSchedule()
    x = torch.randn(4, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    fresh = DPMSolverPlusPlus(s, order=2)
    fresh.set_timesteps(10)
    used = DPMSolverPlusPlus(s, order=2)
    used.set_timesteps(10)
    y = x
    for t in used.timesteps[:4].tolist():  # abandon a run half way
        y = used.step(fixed_eps(y, t), t, y).prev_sample
    used.set_timesteps(10)
    for _, a, b in _run_pair(used, fresh, x):
        assert torch.equal(a.prev_sample, b.prev_sample)


def test_guidance_shifts_predicted_x0():
    s = NoiseSchedule()
    sampler = DDIMSampler(s)
    sampler.set_timesteps(1)  # one step from t = 0 straight to the clean end: out = guided x0
    x = torch.randn(5, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    seen = {}

    def model(x_t, t, cond):
        return fixed_eps(x_t, int(t[0]))

    def guidance(x0_pred, t):
        seen["x0"], seen["t"] = x0_pred, t
        return x0_pred - 2.0  # gradient of 0.5 |x0 - 2|^2

    out = sample_loop(model, sampler, (5, 3), torch.Generator(), guidance=guidance, guidance_scale=0.25,
                      init_sample=x)
    x0 = s.predict_x0(x, fixed_eps(x, 0), 0)
    torch.testing.assert_close(seen["x0"], x0, atol=1e-12, rtol=0)
    assert seen["t"].tolist() == [0] * 5
    torch.testing.assert_close(out, x0 - 0.25 * (x0 - 2.0), atol=1e-9, rtol=0)
    # zero gradient changes nothing
    plain = sample_loop(model, sampler, (5, 3), torch.Generator(), init_sample=x)
    zero = sample_loop(model, sampler, (5, 3), torch.Generator(), guidance=lambda x0, t: torch.zeros_like(x0),
                       init_sample=x)
    torch.testing.assert_close(plain, zero, atol=1e-12, rtol=0)


# ---- errors -----------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs,match", [
    (dict(kind="quadratic"), "kind must be one of"),
    (dict(num_train_timesteps=0), "num_train_timesteps"),
    (dict(num_train_timesteps=10.0), "num_train_timesteps"),
    (dict(beta_start=0.0), "beta_start"),
    (dict(beta_start=0.02, beta_end=0.01), "beta_start <= beta_end"),
    (dict(beta_end=1.0), "beta_end < 1"),
])
def test_bad_schedule_config(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        NoiseSchedule(**kwargs)


def test_bad_sampler_config_and_calls():
    s = NoiseSchedule()
    with pytest.raises(InvalidInputError, match="order must be one of"):
        DPMSolverPlusPlus(s, order=3)
    with pytest.raises(InvalidInputError, match="eta must be"):
        DDIMSampler(s, eta=-0.1)
    with pytest.raises(InvalidInputError, match="variance_type"):
        DDPMSampler(s, variance_type="learned")
    with pytest.raises(InvalidInputError, match="timestep_spacing"):
        DDIMSampler(s, timestep_spacing="linspace")
    x = torch.zeros(2, 3)
    for sampler in (DDPMSampler(s), DDIMSampler(s), DPMSolverPlusPlus(s)):
        with pytest.raises(InvalidInputError, match="before set_timesteps"):
            sampler.step(x, 0, x)
        with pytest.raises(InvalidInputError, match=r"num_inference_steps must be .* \[1, num_train_timesteps=100\]"):
            sampler.set_timesteps(101)
        with pytest.raises(InvalidInputError, match="num_inference_steps"):
            sampler.set_timesteps(0)
        sampler.set_timesteps(10)
        with pytest.raises(InvalidInputError, match="not one of this sampler's timesteps"):
            sampler.step(x, 55, x)
        with pytest.raises(InvalidInputError, match="model_output shape"):
            sampler.step(torch.zeros(2, 4), 90, x)
    ddpm = DDPMSampler(s)
    ddpm.set_timesteps(10)
    with pytest.raises(InvalidInputError, match="generator"):
        ddpm.step(x, 90, x)  # a noisy step needs generator= (no global RNG)
    dpm = DPMSolverPlusPlus(s)
    dpm.set_timesteps(10)
    with pytest.raises(InvalidInputError, match="expected timestep 90"):
        dpm.step(x, 80, x)
    with pytest.raises(InvalidInputError, match="set_timesteps"):
        sample_loop(fixed_eps, DDIMSampler(s), (2, 3), torch.Generator())
    with pytest.raises(InvalidInputError, match="shape"):
        s.add_noise(torch.zeros(2, 3), torch.zeros(2, 4), 5)
    with pytest.raises(InvalidInputError, match="timesteps must lie in"):
        s.add_noise(torch.zeros(2, 3), torch.zeros(2, 3), torch.tensor([0, 100]))



# ---- prediction kinds and inpainting ------------------------------------------------------------


@pytest.mark.parametrize("prediction", ["epsilon", "sample", "v_prediction"])
def test_every_prediction_kind_maps_back_to_noise_and_sample(prediction):
    schedule = NoiseSchedule(kind="cosine")
    g = torch.Generator().manual_seed(0)
    x0, noise = torch.randn(64, 5, generator=g, dtype=torch.float64), torch.randn(64, 5, generator=g, dtype=torch.float64)
    t = torch.randint(0, T, (64,), generator=g)
    x_t = schedule.add_noise(x0, noise, t)
    eps, clean = schedule.to_eps_x0(prediction, schedule.target(prediction, x0, noise, t), x_t, t)
    torch.testing.assert_close(eps, noise, **TOL64)
    torch.testing.assert_close(clean, x0, atol=1e-8, rtol=1e-8)


def test_velocity_matches_diffusers():
    from diffusers import DDPMScheduler

    theirs = DDPMScheduler(num_train_timesteps=T, beta_schedule="squaredcos_cap_v2", prediction_type="v_prediction")
    ours = NoiseSchedule(kind="cosine")
    g = torch.Generator().manual_seed(1)
    x0, noise = torch.randn(32, 4, generator=g), torch.randn(32, 4, generator=g)
    t = torch.randint(0, T, (32,), generator=g)
    torch.testing.assert_close(ours.velocity(x0, noise, t), theirs.get_velocity(x0, noise, t), atol=1e-5, rtol=1e-5)
    with pytest.raises(InvalidInputError, match="prediction must be one of"):
        ours.target("x0", x0, noise, t)


def test_cosine_schedule_reaches_noise_and_trailing_spacing_starts_there():
    schedule = NoiseSchedule(kind="cosine")
    assert schedule.alpha_bar(T - 1) < 1e-3  # the chain ends in noise (the paper's linear one: 0.60)
    assert NoiseSchedule().alpha_bar(T - 1) == pytest.approx(0.6022, abs=1e-3)
    assert schedule.inference_timesteps(10, "trailing")[0] == T - 1


def test_inpainting_keeps_the_known_coordinates_exactly():
    sampler = DPMSolverPlusPlus(NoiseSchedule(kind="cosine"), timestep_spacing="trailing")
    sampler.set_timesteps(10)

    def coupled(x, t, _):  # a stand-in network whose output mixes the coordinates
        return 0.5 * x + 0.2 * x.sum(-1, keepdim=True) / x.shape[-1]

    mask = torch.tensor([True, False, True, False])
    values = torch.tensor([[0.5, 9.0, -1.5, 9.0]]).repeat(6, 1)
    out = sample_loop(coupled, sampler, (6, 4), torch.Generator().manual_seed(0), known=(mask, values))
    torch.testing.assert_close(out[:, mask], values[:, mask], atol=1e-6, rtol=0)
    free = sample_loop(coupled, sampler, (6, 4), torch.Generator().manual_seed(0))
    assert not torch.allclose(out[:, ~mask], free[:, ~mask])  # the known part steers the rest
    with pytest.raises(InvalidInputError, match="known must be"):
        sample_loop(coupled, sampler, (6, 4), torch.Generator().manual_seed(0), known=(mask.float(), values))

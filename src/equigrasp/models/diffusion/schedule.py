"""The Euclidean (variance-preserving) diffusion noise schedule shared by every sampler.

GeoDexGrasp appendix, Table 7 / C.2: T = 100 steps, linear betas in [1e-4, 0.01]. The forward
process is eq. 26, q(h_t | h_{t-1}) = N(sqrt(1 - beta_t) h_{t-1}, beta_t I), and in closed form
eq. 27/28, h_t = sqrt(abar_t) h_0 + sqrt(1 - abar_t) eps with abar_t = prod_{i <= t} (1 - beta_i).

Timesteps are integers 0 .. T-1 (index 0 is the least noisy, as in diffusers). The solvers use
alpha_t = sqrt(abar_t), sigma_t = sqrt(1 - abar_t) and the half log-SNR lambda_t = log(alpha_t /
sigma_t) (Lu et al. 2022). Timestep -1 stands for the clean end of the chain (abar = 1, sigma = 0,
lambda = +inf): the target of the final step of every sampler.

All tables are float64 on the CPU; per-step coefficients are Python floats, so they are applied at
double precision to a sample of any dtype or device.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import torch

from equigrasp.errors import InvalidInputError, require, require_int
from equigrasp.geometry.so3 import require_generator

SCHEDULE_KINDS = ("linear", "scaled_linear", "cosine")
TIMESTEP_SPACINGS = ("leading", "trailing")
PREDICTIONS = ("epsilon", "sample", "v_prediction")  # what a denoiser outputs (diffusers' names)


@dataclasses.dataclass(frozen=True)
class NoiseSchedule:
    """Beta schedule of a DDPM (Ho et al. 2020); defaults are GeoDexGrasp's (Table 7).

    kind: "linear" (betas = linspace(beta_start, beta_end, T)), "scaled_linear" (linspace of the
    square roots, squared) or "cosine" (Nichol & Dhariwal 2021, eq. 17, s = 0.008, betas clipped at
    0.999; beta_start / beta_end are not used). Same formulas as diffusers' "linear",
    "scaled_linear" and "squaredcos_cap_v2".
    """

    num_train_timesteps: int = 100
    beta_start: float = 1e-4
    beta_end: float = 0.01
    kind: str = "linear"

    def __post_init__(self) -> None:
        n = self.num_train_timesteps
        require_int(n, "num_train_timesteps")
        if self.kind not in SCHEDULE_KINDS:
            raise InvalidInputError(f"kind must be one of {SCHEDULE_KINDS}, got {self.kind!r}")
        b0, b1 = self.beta_start, self.beta_end
        if not (isinstance(b0, (int, float)) and isinstance(b1, (int, float)) and 0.0 < b0 <= b1 < 1.0):
            raise InvalidInputError(
                f"need 0 < beta_start <= beta_end < 1, got beta_start={b0!r}, beta_end={b1!r}"
            )

    # ---- tables (T,) float64 -------------------------------------------------------------------
    @functools.cached_property
    def betas(self) -> torch.Tensor:
        """(T,) float64 beta_t of eq. 26."""
        n = self.num_train_timesteps
        if self.kind == "linear":
            return torch.linspace(self.beta_start, self.beta_end, n, dtype=torch.float64)
        if self.kind == "scaled_linear":
            return torch.linspace(self.beta_start**0.5, self.beta_end**0.5, n, dtype=torch.float64) ** 2

        def abar(s: float) -> float:  # Nichol & Dhariwal 2021, eq. 17
            return math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2

        betas = [min(1.0 - abar((i + 1) / n) / abar(i / n), 0.999) for i in range(n)]
        return torch.tensor(betas, dtype=torch.float64)

    @functools.cached_property
    def alphas(self) -> torch.Tensor:
        """(T,) float64 alpha_t = 1 - beta_t."""
        return 1.0 - self.betas

    @functools.cached_property
    def alphas_cumprod(self) -> torch.Tensor:
        """(T,) float64 abar_t = prod_{i <= t} alpha_i (eq. 27)."""
        return torch.cumprod(self.alphas, dim=0)

    # ---- per-timestep scalars (t = -1 is the clean end) ----------------------------------------
    def alpha_bar(self, t: int) -> float:
        """abar_t for an int timestep in [-1, T-1]; abar_{-1} = 1."""
        t = self._check_scalar_t(t, allow_clean=True)
        return 1.0 if t < 0 else float(self.alphas_cumprod[t])

    def alpha_sigma(self, t: int) -> tuple[float, float]:
        """(alpha_t, sigma_t) = (sqrt(abar_t), sqrt(1 - abar_t)); (1, 0) at t = -1."""
        abar = self.alpha_bar(t)
        return math.sqrt(abar), math.sqrt(1.0 - abar)

    def snr(self, t: int) -> float:
        """Signal-to-noise ratio abar_t / (1 - abar_t); +inf at t = -1."""
        abar = self.alpha_bar(t)
        return math.inf if abar == 1.0 else abar / (1.0 - abar)

    def lambda_(self, t: int) -> float:
        """Half log-SNR lambda_t = log(alpha_t / sigma_t) (Lu et al. 2022); +inf at t = -1."""
        abar = self.alpha_bar(t)
        return math.inf if abar == 1.0 else 0.5 * (math.log(abar) - math.log1p(-abar))

    # ---- batched forward process ---------------------------------------------------------------
    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor | int) -> torch.Tensor:
        """h_t = sqrt(abar_t) h_0 + sqrt(1 - abar_t) eps (eq. 28).

        x0, noise: (B, ...) same shape; t: (B,) long or an int. Returns (B, ...) in x0's dtype.
        """
        require(noise.shape == x0.shape, f"noise shape {tuple(noise.shape)} must equal x0 shape {tuple(x0.shape)}")
        a, s = self._coeffs(t, x0)
        return a * x0 + s * noise

    def predict_x0(self, x_t: torch.Tensor, eps: torch.Tensor, t: torch.Tensor | int) -> torch.Tensor:
        """Clean sample from a noise prediction, h_0 = (h_t - sqrt(1 - abar_t) eps) / sqrt(abar_t).

        Inverts eq. 28 (Ho et al. 2020, eq. 15). x_t, eps: (B, ...); t: (B,) long or an int.
        """
        require(eps.shape == x_t.shape, f"eps shape {tuple(eps.shape)} must equal x_t shape {tuple(x_t.shape)}")
        a, s = self._coeffs(t, x_t)
        return (x_t - s * eps) / a

    def predict_eps(self, x_t: torch.Tensor, x0: torch.Tensor, t: torch.Tensor | int) -> torch.Tensor:
        """Noise implied by a clean-sample estimate, eps = (h_t - sqrt(abar_t) h_0) / sqrt(1 - abar_t)."""
        require(x0.shape == x_t.shape, f"x0 shape {tuple(x0.shape)} must equal x_t shape {tuple(x_t.shape)}")
        a, s = self._coeffs(t, x_t)
        return (x_t - a * x0) / s

    def velocity(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor | int) -> torch.Tensor:
        """v = sqrt(abar_t) eps - sqrt(1 - abar_t) h_0 (Salimans & Ho 2022, the v-prediction target)."""
        require(noise.shape == x0.shape, f"noise shape {tuple(noise.shape)} must equal x0 shape {tuple(x0.shape)}")
        a, s = self._coeffs(t, x0)
        return a * noise - s * x0

    def target(self, prediction: str, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor | int) -> torch.Tensor:
        """What a denoiser of kind ``prediction`` (:data:`PREDICTIONS`) is trained to output at
        h_t = add_noise(x0, noise, t): the noise, the clean sample, or v."""
        _check_prediction(prediction)
        if prediction == "epsilon":
            return noise
        return x0 if prediction == "sample" else self.velocity(x0, noise, t)

    def to_eps_x0(self, prediction: str, output: torch.Tensor, x_t: torch.Tensor,
                  t: torch.Tensor | int) -> tuple[torch.Tensor, torch.Tensor]:
        """(eps, h_0) implied by a denoiser ``output`` of kind ``prediction`` at (x_t, t).

        epsilon: h_0 = (x_t - sigma eps) / alpha; sample: eps = (x_t - alpha h_0) / sigma;
        v: eps = alpha v + sigma x_t, h_0 = alpha x_t - sigma v (exact, since alpha^2 + sigma^2 = 1).
        With a schedule whose last abar is ~0, only "sample" and "v_prediction" give a usable h_0
        at the first sampling step (Lin et al. 2023)."""
        _check_prediction(prediction)
        require(output.shape == x_t.shape, f"output shape {tuple(output.shape)} must equal x_t shape {tuple(x_t.shape)}")
        if prediction == "epsilon":
            return output, self.predict_x0(x_t, output, t)
        if prediction == "sample":
            return self.predict_eps(x_t, output, t), output
        a, s = self._coeffs(t, x_t)
        return a * output + s * x_t, a * x_t - s * output

    def sample_timesteps(self, batch: int, generator: torch.Generator, device=None) -> torch.Tensor:
        """(batch,) long training timesteps, uniform on {0, ..., T-1}."""
        require_generator(generator, "NoiseSchedule.sample_timesteps")
        require_int(batch, "batch")
        t = torch.randint(0, self.num_train_timesteps, (batch,), generator=generator, device=generator.device)
        return t.to(device) if device is not None else t

    # ---- inference timesteps -------------------------------------------------------------------
    def inference_timesteps(self, num_inference_steps: int, spacing: str = "leading") -> torch.Tensor:
        """(n,) long, strictly descending timesteps for an n-step sampler (diffusers' formulas).

        "leading": k * (T // n) for k = n-1 .. 0 (diffusers' DDPM/DDIM default; 10 of 100 steps
        gives 90, 80, ..., 0). "trailing": round(T - k * T / n) - 1 for k = 0 .. n-1 (starts at
        T - 1; gives 99, 89, ..., 9). Lin et al. 2023, Table 2.
        """
        n, big_t = num_inference_steps, self.num_train_timesteps
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= big_t:
            raise InvalidInputError(
                f"num_inference_steps must be an int in [1, num_train_timesteps={big_t}], got {n!r}"
            )
        if spacing == "leading":
            steps = np.arange(n)[::-1] * (big_t // n)
        elif spacing == "trailing":
            # np.arange as diffusers builds it (same rounding); float error can add an (n+1)-th
            # entry at ~0 (e.g. T = 100, n = 29), which diffusers keeps as timestep -1: drop it.
            steps = np.round(np.arange(big_t, 0, -big_t / n)[:n]).astype(np.int64) - 1
        else:
            raise InvalidInputError(f"timestep spacing must be one of {TIMESTEP_SPACINGS}, got {spacing!r}")
        return torch.from_numpy(np.ascontiguousarray(steps, dtype=np.int64))

    # ---- helpers -------------------------------------------------------------------------------
    def _check_scalar_t(self, t, *, allow_clean: bool) -> int:
        if isinstance(t, torch.Tensor):
            require(t.numel() == 1, f"expected a single timestep, got a tensor of shape {tuple(t.shape)}")
            t = t.item()
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)):
            raise InvalidInputError(f"timestep must be an int, got {t!r}")
        low = -1 if allow_clean else 0
        require(low <= t < self.num_train_timesteps, f"timestep {t} outside [{low}, {self.num_train_timesteps - 1}]")
        return int(t)

    def _coeffs(self, t: torch.Tensor | int, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(sqrt(abar_t), sqrt(1 - abar_t)) shaped (B, 1, ...) to broadcast against x (B, ...)."""
        if not isinstance(t, torch.Tensor) or t.ndim == 0:
            t = torch.full((x.shape[0] if x.ndim else 1,), self._check_scalar_t(t, allow_clean=False))
        require(
            t.ndim == 1 and x.ndim >= 1 and t.shape[0] == x.shape[0],
            f"t must be an int or a (B,) tensor with B = x.shape[0] = {x.shape[0] if x.ndim else None}, "
            f"got shape {tuple(t.shape)}",
        )
        require(not t.is_floating_point(), f"t must hold integer timesteps, got dtype {t.dtype}")
        t = t.to("cpu", torch.long)
        require(
            bool(((t >= 0) & (t < self.num_train_timesteps)).all()),
            f"timesteps must lie in [0, {self.num_train_timesteps - 1}], got min {int(t.min())}, max {int(t.max())}",
        )
        abar = self.alphas_cumprod[t].reshape(-1, *([1] * (x.ndim - 1)))
        a = abar.sqrt().to(device=x.device, dtype=x.dtype)
        s = (1.0 - abar).sqrt().to(device=x.device, dtype=x.dtype)
        return a, s


def _check_prediction(prediction: str) -> None:
    require(prediction in PREDICTIONS, f"prediction must be one of {PREDICTIONS}, got {prediction!r}")

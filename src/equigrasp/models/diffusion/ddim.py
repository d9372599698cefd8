"""DDIM sampling (Song et al. 2021), as diffusers' DDIMScheduler with epsilon prediction.

One step from timestep t to the previous inference timestep s (s = -1, abar_s = 1, after the last
timestep, i.e. diffusers' ``set_alpha_to_one=True``):

    x0      = (x_t - sqrt(1 - abar_t) eps) / sqrt(abar_t)                       Song eq. 12, "predicted x0"
    sigma_t = eta sqrt((1 - abar_s) / (1 - abar_t)) sqrt(1 - abar_t / abar_s)    Song eq. 16
    x_s     = sqrt(abar_s) x0 + sqrt(1 - abar_s - sigma_t^2) eps + sigma_t z     Song eq. 12

eta = 0 is the deterministic DDIM (the probability-flow discretisation, equal to first-order
DPM-Solver++); eta = 1 has DDPM's "fixed_small" variance.
"""

from __future__ import annotations

import math

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.models.diffusion.loop import Sampler, StepOutput
from equigrasp.models.diffusion.schedule import NoiseSchedule


class DDIMSampler(Sampler):
    """DDIM with stochasticity ``eta`` >= 0 (0: deterministic, no generator needed)."""

    name = "ddim"

    def __init__(self, schedule: NoiseSchedule | None = None, *, eta: float = 0.0, timestep_spacing: str = "leading"):
        super().__init__(schedule, timestep_spacing=timestep_spacing)
        if isinstance(eta, bool) or not isinstance(eta, (int, float)) or not eta >= 0.0:
            raise InvalidInputError(f"eta must be a float >= 0 (0 = deterministic DDIM), got {eta!r}")
        self.eta = float(eta)

    def step(
        self,
        model_output: torch.Tensor,
        t,
        sample: torch.Tensor,
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> StepOutput:
        """model_output: eps (B, ...); sample: x_t (B, ...); noise: optional z (B, ...) when eta > 0."""
        _, t, prev_t = self._locate(model_output, t, sample)
        abar_t, abar_s = self.schedule.alpha_bar(t), self.schedule.alpha_bar(prev_t)
        x0 = (sample - math.sqrt(1.0 - abar_t) * model_output) / math.sqrt(abar_t)
        sigma = self.eta * math.sqrt((1.0 - abar_s) / (1.0 - abar_t) * (1.0 - abar_t / abar_s))  # eq. 16
        direction = math.sqrt(max(1.0 - abar_s - sigma**2, 0.0)) * model_output
        prev = math.sqrt(abar_s) * x0 + direction  # eq. 12
        if sigma > 0.0:
            prev = prev + sigma * self._noise(sample, generator, noise, "DDIMSampler.step (eta > 0)")
        return StepOutput(prev_sample=prev, pred_original_sample=x0)

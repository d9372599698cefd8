"""DDPM ancestral sampling (Ho et al. 2020), as diffusers' DDPMScheduler with epsilon prediction.

One step from timestep t to the previous one s (s = t - 1 with all T steps; with fewer inference
steps s is the next entry of ``timesteps``, and the stride uses the effective beta
1 - abar_t / abar_s; s = -1, abar_s = 1, after the last timestep):

    x0     = (x_t - sqrt(1 - abar_t) eps) / sqrt(abar_t)                      Ho eq. 15
    mu     = sqrt(abar_s) beta_t / (1 - abar_t) x0
             + sqrt(abar_t / abar_s) (1 - abar_s) / (1 - abar_t) x_t           Ho eq. 7
    var    = (1 - abar_s) / (1 - abar_t) beta_t   ("fixed_small", beta-tilde)  Ho eq. 7
             or beta_t                             ("fixed_large")             Ho Sec. 3.2
    x_s    = mu + sqrt(var) z,  z ~ N(0, I)  (no noise on the step to s = -1)
"""

from __future__ import annotations

import math

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.models.diffusion.loop import Sampler, StepOutput
from equigrasp.models.diffusion.schedule import NoiseSchedule

VARIANCE_TYPES = ("fixed_small", "fixed_large")


class DDPMSampler(Sampler):
    """Ancestral DDPM sampler; ``generator`` (or explicit ``noise``) feeds z on every noisy step.

    clip_sample: clamp x0 to [-clip_sample_range, clip_sample_range] (off by default; diffusers'
    default is on, for images in [-1, 1]).
    """

    name = "ddpm"

    def __init__(
        self,
        schedule: NoiseSchedule | None = None,
        *,
        variance_type: str = "fixed_small",
        clip_sample: bool = False,
        clip_sample_range: float = 1.0,
        timestep_spacing: str = "leading",
    ) -> None:
        super().__init__(schedule, timestep_spacing=timestep_spacing)
        if variance_type not in VARIANCE_TYPES:
            raise InvalidInputError(f"variance_type must be one of {VARIANCE_TYPES}, got {variance_type!r}")
        if not clip_sample_range > 0:
            raise InvalidInputError(f"clip_sample_range must be > 0, got {clip_sample_range!r}")
        self.variance_type = variance_type
        self.clip_sample = bool(clip_sample)
        self.clip_sample_range = float(clip_sample_range)

    def step(
        self,
        model_output: torch.Tensor,
        t,
        sample: torch.Tensor,
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> StepOutput:
        """model_output: eps (B, ...); sample: x_t (B, ...); noise: optional z (B, ...) instead of drawing it."""
        _, t, prev_t = self._locate(model_output, t, sample)
        abar_t, abar_s = self.schedule.alpha_bar(t), self.schedule.alpha_bar(prev_t)
        beta_t = 1.0 - abar_t / abar_s  # effective beta over the stride t -> s
        x0 = (sample - math.sqrt(1.0 - abar_t) * model_output) / math.sqrt(abar_t)  # Ho eq. 15
        if self.clip_sample:
            x0 = x0.clamp(-self.clip_sample_range, self.clip_sample_range)
        # posterior mean mu~(x_t, x0), Ho eq. 7
        coef_x0 = math.sqrt(abar_s) * beta_t / (1.0 - abar_t)
        coef_xt = math.sqrt(abar_t / abar_s) * (1.0 - abar_s) / (1.0 - abar_t)
        prev = coef_x0 * x0 + coef_xt * sample
        if prev_t >= 0:
            var = (1.0 - abar_s) / (1.0 - abar_t) * beta_t if self.variance_type == "fixed_small" else beta_t
            prev = prev + math.sqrt(var) * self._noise(sample, generator, noise, "DDPMSampler.step")
        return StepOutput(prev_sample=prev, pred_original_sample=x0)

"""The sampler contract (diffusers-like) and a small reverse-diffusion loop.

Contract (STYLE.md point 3): ``sampler.set_timesteps(n)`` fills ``sampler.timesteps`` (n,) long,
descending, and resets any solver history; the caller then runs, for each ``t`` in that order,
``out = sampler.step(model_output, t, sample, generator=g)`` with ``model_output`` the noise
prediction eps(x_t, t) and uses ``out.prev_sample`` (and ``out.pred_original_sample``, the
clean-sample estimate at t). The step after the last timestep lands on the clean end (t = -1).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import torch

from equigrasp.errors import InvalidInputError, require
from equigrasp.geometry.so3 import require_generator
from equigrasp.models.diffusion.schedule import TIMESTEP_SPACINGS, NoiseSchedule


@dataclasses.dataclass
class StepOutput:
    """prev_sample: (B, ...) sample at the next (less noisy) timestep; pred_original_sample: (B, ...) x0 estimate."""

    prev_sample: torch.Tensor
    pred_original_sample: torch.Tensor


class Sampler:
    """Base of the samplers: timestep bookkeeping shared by DDPM, DDIM and DPM-Solver++.

    A sampler class says its registry ``name`` and the config ``options`` its constructor takes
    beyond the schedule and the timestep spacing (:func:`~equigrasp.models.diffusion.make_sampler`)."""

    name: str = ""
    options: tuple[str, ...] = ()

    def __init__(self, schedule: NoiseSchedule | None = None, *, timestep_spacing: str = "leading") -> None:
        if schedule is None:
            schedule = NoiseSchedule()
        if not isinstance(schedule, NoiseSchedule):
            raise InvalidInputError(f"schedule must be a NoiseSchedule, got {type(schedule).__name__}")
        if timestep_spacing not in TIMESTEP_SPACINGS:
            raise InvalidInputError(f"timestep_spacing must be one of {TIMESTEP_SPACINGS}, got {timestep_spacing!r}")
        self.schedule = schedule
        self.timestep_spacing = timestep_spacing
        self.num_inference_steps: int | None = None
        self.timesteps = torch.empty(0, dtype=torch.long)

    def set_timesteps(self, num_inference_steps: int) -> None:
        """Choose n inference timesteps (``self.timesteps``, (n,) long descending) and reset history."""
        self.timesteps = self.schedule.inference_timesteps(num_inference_steps, self.timestep_spacing)
        self.num_inference_steps = num_inference_steps
        self._reset()

    def step(self, model_output: torch.Tensor, t, sample: torch.Tensor, generator: torch.Generator | None = None):
        raise NotImplementedError

    def _reset(self) -> None:
        """Clear solver history (multistep solvers override)."""

    def _noise(self, sample: torch.Tensor, generator: torch.Generator | None, noise: torch.Tensor | None,
               where: str) -> torch.Tensor:
        """The step's z: ``noise`` if given (shape-checked), else drawn from ``generator``."""
        if noise is None:
            generator = require_generator(generator, where)
            return torch.randn(sample.shape, generator=generator, dtype=sample.dtype, device=generator.device)
        if noise.shape != sample.shape:
            raise InvalidInputError(f"noise shape {tuple(noise.shape)} must equal sample shape {tuple(sample.shape)}")
        return noise.to(sample.device)

    def _locate(self, model_output: torch.Tensor, t, sample: torch.Tensor) -> tuple[int, int, int]:
        """Validate a step call; return (index of t in self.timesteps, t, previous timestep or -1)."""
        if self.num_inference_steps is None:
            raise InvalidInputError(f"{type(self).__name__}.step() called before set_timesteps(num_inference_steps)")
        require(
            isinstance(model_output, torch.Tensor) and isinstance(sample, torch.Tensor)
            and model_output.shape == sample.shape,
            f"model_output shape {tuple(getattr(model_output, 'shape', ()))} must equal sample shape "
            f"{tuple(getattr(sample, 'shape', ()))}",
        )
        t = self.schedule._check_scalar_t(t, allow_clean=False)
        hits = (self.timesteps == t).nonzero()
        require(len(hits) == 1, f"timestep {t} is not one of this sampler's timesteps {self.timesteps.tolist()}")
        i = int(hits[0])
        prev_t = int(self.timesteps[i + 1]) if i + 1 < len(self.timesteps) else -1
        return i, t, prev_t


def sample_loop(
    model_fn: Callable[[torch.Tensor, torch.Tensor, Any], torch.Tensor],
    scheduler: Sampler,
    shape: tuple[int, ...],
    generator: torch.Generator,
    cond: Any = None,
    guidance: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    *,
    guidance_scale: float = 1.0,
    init_sample: torch.Tensor | None = None,
    dtype: torch.dtype = torch.float32,
    known: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """Run the reverse chain over ``scheduler.timesteps``; returns the clean sample (B, ...).

    model_fn(x_t (B, ...), t (B,) long, cond) -> eps (B, ...), called under ``torch.no_grad``.
    The chain starts from ``init_sample`` or x_T ~ N(0, I) drawn with ``generator`` (on its device).
    ``scheduler.set_timesteps(scheduler.num_inference_steps)`` is called first, so solver history
    never leaks between calls; call ``set_timesteps(n)`` once before to choose n.

    Guidance: ``guidance(x0_pred (B, ...), t (B,) long) -> gradient (B, ...)`` of a cost on the
    predicted clean sample. Before each step, x0 <- x0 - guidance_scale * gradient, and the model
    output is replaced by the noise that this x0 implies, eps = (x_t - sqrt(abar_t) x0) /
    sqrt(1 - abar_t), so every sampler steps from the guided estimate. ``x0_pred`` is detached;
    a callback that needs autograd enables it itself (``with torch.enable_grad(): ...``).

    Inpainting: ``known = (mask (D,) bool, values (B, D))`` fixes the masked coordinates of the
    clean sample. At the start and after every step they are replaced by ``values`` noised to the
    chain's current timestep with fresh noise from ``generator`` (replacement sampling, RePaint
    without resampling), and the final sample carries ``values`` there exactly.
    """
    require_generator(generator, "sample_loop")
    if scheduler.num_inference_steps is None:
        raise InvalidInputError("sample_loop: call scheduler.set_timesteps(num_inference_steps) first")
    scheduler.set_timesteps(scheduler.num_inference_steps)
    if init_sample is None:
        x = torch.randn(tuple(shape), generator=generator, device=generator.device, dtype=dtype)
    else:
        require(
            tuple(init_sample.shape) == tuple(shape),
            f"init_sample shape {tuple(init_sample.shape)} must equal shape {tuple(shape)}",
        )
        x = init_sample.detach().clone()
    schedule = scheduler.schedule

    def clamp_known(x: torch.Tensor, t: int) -> torch.Tensor:
        if known is None:
            return x
        mask, values = known
        a, s = schedule.alpha_sigma(t)
        noise = torch.randn(values.shape, generator=generator, device=generator.device, dtype=x.dtype)
        x = x.clone()
        x[:, mask] = (a * values.to(x) + s * noise)[:, mask]
        return x

    if known is not None:
        mask, values = known
        require(mask.dtype == torch.bool and tuple(mask.shape) == tuple(shape[1:]) and
                tuple(values.shape) == tuple(shape),
                f"known must be (mask {tuple(shape[1:])} bool, values {tuple(shape)}), got "
                f"({tuple(mask.shape)} {mask.dtype}, {tuple(values.shape)})")
    timesteps = scheduler.timesteps.tolist()
    x = clamp_known(x, timesteps[0])
    for k, t in enumerate(timesteps):
        t_batch = torch.full((x.shape[0],), t, dtype=torch.long, device=x.device)
        with torch.no_grad():
            eps = model_fn(x, t_batch, cond)
        if guidance is not None:
            x0 = schedule.predict_x0(x, eps, t).detach()
            grad = guidance(x0, t_batch)
            require(
                isinstance(grad, torch.Tensor) and grad.shape == x0.shape,
                f"guidance must return a tensor of shape {tuple(x0.shape)}, got {tuple(getattr(grad, 'shape', ()))}",
            )
            eps = schedule.predict_eps(x, x0 - guidance_scale * grad.detach(), t)
        x = scheduler.step(eps, t, x, generator=generator).prev_sample
        x = clamp_known(x, timesteps[k + 1] if k + 1 < len(timesteps) else -1)
    return x

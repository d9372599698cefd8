"""Euclidean diffusion: the noise schedule, DDPM / DDIM / DPM-Solver++ samplers and a reverse loop.

Samplers share one contract (diffusers-like): ``set_timesteps(n)``, ``.timesteps`` (n,) long
descending, ``step(eps, t, x_t, generator=None) -> StepOutput(prev_sample, pred_original_sample)``.
The sampler registry, :data:`SAMPLERS`, holds them by name; a method's config names one and
:func:`make_sampler` builds it. A new sampler (an SO(3) or SE(3) step behind the same contract)
is a file here with a :class:`Sampler` subclass, added to :data:`SAMPLERS`.
"""

from __future__ import annotations

from equigrasp.errors import UnknownNameError
from equigrasp.models.diffusion.ddim import DDIMSampler
from equigrasp.models.diffusion.ddpm import VARIANCE_TYPES, DDPMSampler
from equigrasp.models.diffusion.dpm_solver import SOLVER_ORDERS, DPMSolverPlusPlus
from equigrasp.models.diffusion.loop import Sampler, StepOutput, sample_loop
from equigrasp.models.diffusion.schedule import (
    SCHEDULE_KINDS,
    TIMESTEP_SPACINGS,
    NoiseSchedule,
)

SAMPLERS: dict[str, type[Sampler]] = {cls.name: cls for cls in (DPMSolverPlusPlus, DDIMSampler, DDPMSampler)}


def sampler_names() -> tuple[str, ...]:
    """Registered sampler names (``dpmsolver++``, ``ddim``, ``ddpm``)."""
    return tuple(SAMPLERS)


def make_sampler(name: str, schedule: NoiseSchedule, steps: int, *, timestep_spacing: str = "leading",
                 **options) -> Sampler:
    """A fresh sampler ``name`` on ``schedule`` with ``set_timesteps(steps)`` done. ``options`` are
    a config's sampler settings (e.g. ``order``); each sampler takes the ones it declares in
    :attr:`Sampler.options`."""
    if name not in SAMPLERS:
        raise UnknownNameError(f"unknown sampler {name!r}; samplers: {', '.join(SAMPLERS)}")
    cls = SAMPLERS[name]
    sampler = cls(schedule, timestep_spacing=timestep_spacing, **{k: v for k, v in options.items() if k in cls.options})
    sampler.set_timesteps(steps)
    return sampler


__all__ = [
    "SAMPLERS",
    "DDIMSampler",
    "DDPMSampler",
    "DPMSolverPlusPlus",
    "NoiseSchedule",
    "SCHEDULE_KINDS",
    "SOLVER_ORDERS",
    "Sampler",
    "StepOutput",
    "TIMESTEP_SPACINGS",
    "VARIANCE_TYPES",
    "make_sampler",
    "sample_loop",
    "sampler_names",
]

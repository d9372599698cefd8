"""DPM-Solver++ multistep, orders 1 and 2 (Lu et al. 2022, "DPM-Solver++"), data prediction.

The probability-flow ODE of the VP diffusion is solved in lambda = log(alpha / sigma) with the
data-prediction model x_theta(x_t, t) = (x_t - sigma_t eps_theta) / alpha_t (the epsilon output
of the network converted, Lu et al. 2022 Sec. 3.1). Its exact solution from s to t is

    x_t = (sigma_t / sigma_s) x_s + sigma_t int_{lambda_s}^{lambda_t} e^lambda x_theta dlambda,

and with h = lambda_t - lambda_s the two updates are (same as diffusers' "dpmsolver++",
solver_type="midpoint"):

    order 1 (= DDIM, eta = 0):  x_t = (sigma_t / sigma_s) x_s - alpha_t (e^{-h} - 1) x_theta(s)
    order 2 (Algorithm 2, DPM-Solver++(2M)), with r = h_prev / h and the previous step's
    x_theta(s') kept from the last call:
        D   = (1 + 1 / (2 r)) x_theta(s) - (1 / (2 r)) x_theta(s')
        x_t = (sigma_t / sigma_s) x_s - alpha_t (e^{-h} - 1) D

The first step has no history and is first order. The last step goes to the clean end
(sigma = 0, lambda = +inf, h = inf), where the first-order update returns x_theta(s) and the
second-order correction is undefined, so it is always first order: diffusers'
``final_sigmas_type="zero"`` (its default), which also covers its ``lower_order_final`` for orders
<= 2. History is the per-call list of data predictions; ``set_timesteps`` clears it and ``step``
must be called with the timesteps in order.
"""

from __future__ import annotations

import math

import torch

from equigrasp.errors import InvalidInputError
from equigrasp.models.diffusion.loop import Sampler, StepOutput
from equigrasp.models.diffusion.schedule import NoiseSchedule

SOLVER_ORDERS = (1, 2)


class DPMSolverPlusPlus(Sampler):
    """Deterministic multistep DPM-Solver++ for an epsilon-prediction model (GeoDexGrasp: 10 steps, order 1)."""

    name = "dpmsolver++"
    options = ("order",)

    def __init__(self, schedule: NoiseSchedule | None = None, *, order: int = 1, timestep_spacing: str = "leading"):
        super().__init__(schedule, timestep_spacing=timestep_spacing)
        if isinstance(order, bool) or order not in SOLVER_ORDERS:
            raise InvalidInputError(f"order must be one of {SOLVER_ORDERS}, got {order!r}")
        self.order = order
        self._reset()

    def _reset(self) -> None:
        self._step_index = 0
        self._prev_x0: torch.Tensor | None = None  # x_theta at the previous timestep s'
        self._prev_h: float | None = None  # lambda_s - lambda_s'

    def step(
        self,
        model_output: torch.Tensor,
        t,
        sample: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> StepOutput:
        """model_output: eps (B, ...); sample: x_s (B, ...) at timestep t. ``generator`` is unused (deterministic)."""
        i, t, prev_t = self._locate(model_output, t, sample)
        if i != self._step_index:
            n = len(self.timesteps)
            expected = int(self.timesteps[self._step_index]) if self._step_index < n else "none (all steps done)"
            raise InvalidInputError(
                f"DPMSolverPlusPlus.step expected timestep {expected} (step {self._step_index} of {n}), got {t}; "
                "call the timesteps in order, and set_timesteps() again to restart"
            )
        sched = self.schedule
        alpha_s, sigma_s = sched.alpha_sigma(t)
        x0 = (sample - sigma_s * model_output) / alpha_s  # data prediction x_theta(x_s, s)
        if prev_t < 0:
            prev = x0  # sigma_t = 0, alpha_t = 1, e^{-h} = 0: the first-order update is x_theta
            h = math.inf
        else:
            alpha_t, sigma_t = sched.alpha_sigma(prev_t)
            h = sched.lambda_(prev_t) - sched.lambda_(t)
            phi = -alpha_t * math.expm1(-h)  # -alpha_t (e^{-h} - 1)
            if self.order == 1 or self._prev_x0 is None:
                d = x0
            else:
                r = self._prev_h / h
                d = (1.0 + 0.5 / r) * x0 - (0.5 / r) * self._prev_x0  # Algorithm 2
            prev = (sigma_t / sigma_s) * sample + phi * d
        self._prev_x0, self._prev_h = x0, h
        self._step_index += 1
        return StepOutput(prev_sample=prev, pred_original_sample=x0)

"""The optimisation-based synthesiser as a :class:`~equigrasp.methods.base.GraspSampler`: what a
user gets without learning, and the benchmark row "synthesiser at a matched time budget".

It optimises against the object's exact signed distance, so it is built for one object (like
:class:`~equigrasp.methods.base.OracleGenerator`): ``sample`` checks the cloud and ignores it.
``seconds`` gives it a wall-clock budget per ``sample`` call instead of a number of iterations:
the iteration count is set from a short timed probe run, so a budget matched to a learned
model's sampling time compares the two at equal cost.
"""

from __future__ import annotations

import dataclasses
import time

import torch

from equigrasp.data.synthesis.config import SynthesisConfig, synthesis_preset
from equigrasp.data.synthesis.optimise import synthesise
from equigrasp.errors import require, require_int
from equigrasp.grasp import Grasp
from equigrasp.methods.base import check_cloud

PROBE_ITERATIONS = 10


def result_grasps(hand, result, object_id: str | None) -> Grasp:
    """A :class:`SynthesisResult`'s grasps (float32, joints clipped into the hand's limits)."""
    limits = hand.joint_limits.to(result.joints.dtype)
    joints = torch.minimum(torch.maximum(result.joints, limits[:, 0]), limits[:, 1])
    return Grasp(hand.name, result.rotation.float(), result.translation.float(), joints.float(),
                 tuple(hand.joint_names), object_id=object_id)


class SynthesisGenerator:
    """DexGraspNet-style annealing (``equigrasp synth``'s optimiser) for one object.

    Args:
        hand: a HandModel; obj: the ObjectModel to grasp (its own frame).
        config: synthesis config (default: the ``fast`` preset); ``batch_size`` is replaced by
            each call's ``n``.
        seconds: wall-clock budget per ``sample`` call (None: ``config.iterations`` as given).
    """

    def __init__(self, hand, obj, config: SynthesisConfig | None = None, *, seconds: float | None = None):
        require(seconds is None or seconds > 0, f"seconds must be > 0 or None, got {seconds!r}")
        self.hand, self.obj = hand, obj
        self.config = synthesis_preset("fast") if config is None else config
        self.seconds = seconds
        self.last_iterations: int | None = None

    def iterations_for(self, n: int, generator: torch.Generator) -> int:
        """Annealing steps that fit ``seconds`` for a batch of ``n`` (from a timed probe run)."""
        if self.seconds is None:
            return self.config.iterations
        probe = dataclasses.replace(self.config, batch_size=n, iterations=PROBE_ITERATIONS)
        start = time.perf_counter()
        synthesise(self.hand, self.obj, probe, generator=torch.Generator().manual_seed(generator.initial_seed()))
        per_step = (time.perf_counter() - start) / PROBE_ITERATIONS
        return max(1, int(self.seconds / per_step) - PROBE_ITERATIONS)

    def sample(self, cloud: torch.Tensor | None, n: int, *, generator: torch.Generator | None = None) -> Grasp:
        """``n`` optimised grasps (joints clipped into the limits); ``cloud`` is checked, then ignored."""
        if cloud is not None:
            check_cloud(cloud, "SynthesisGenerator.sample")
        require_int(n, "n")
        generator = torch.Generator().manual_seed(0) if generator is None else generator
        self.last_iterations = self.iterations_for(n, generator)
        config = dataclasses.replace(self.config, batch_size=n, iterations=self.last_iterations)
        result = synthesise(self.hand, self.obj, config, generator=generator)
        return result_grasps(self.hand, result, getattr(self.obj, "name", None))

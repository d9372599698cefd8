"""The MuJoCo shake test (:mod:`equigrasp.sim`) as a judge for :func:`equigrasp.eval.evaluate`:
judge ``shake`` of the registry (:mod:`equigrasp.eval.judges`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from equigrasp.eval.judge import DIRECTIONS, JudgeOutcome
from equigrasp.progress import Progress
from equigrasp.grasp import Grasp


def outcome_from_shake(results: Sequence) -> JudgeOutcome:
    """A :class:`JudgeOutcome` from B :class:`equigrasp.sim.ShakeResult` (rotation in deg)."""
    names = DIRECTIONS
    count = len(results)
    return JudgeOutcome(
        success=np.array([r.success for r in results], dtype=bool),
        direction_success=np.array([r.passed for r in results], dtype=bool).reshape(count, len(names)),
        direction_names=names,
        displacement_m=np.array([r.displacements for r in results], dtype=float).reshape(count, len(names)),
        rotation_deg=np.degrees(np.array([r.rotations for r in results], dtype=float)).reshape(count, len(names)),
    )


class ShakeJudge:
    """``judge(grasp, obj) -> JudgeOutcome`` running the shake test (:func:`equigrasp.sim.judge_grasps`).

    Args:
        preset: a preset name (``"default"``, ``"dexgraspbench"``) or a ShakeConfig.
        backend, workers, address: as :func:`equigrasp.sim.judge_grasps` takes them (default: a
            local process pool over all cores).
        progress: print per-grasp progress to stderr (None: for more than one grasp).
    """

    def __init__(self, preset="default", *, backend: str = "process", workers: int | None = None,
                 address: str | None = None, progress: bool | None = None):
        from equigrasp.sim.config import get_preset

        self.config = get_preset(preset)
        self.preset = self.config.name
        self.name = f"shake:{self.config.name}"
        self.backend, self.workers, self.address = backend, workers, address
        self.progress = progress

    @property
    def physics(self) -> dict:
        """The friction and object mass the force metrics use: the preset's
        (:class:`~equigrasp.eval.evaluate.EvalConfig` fields)."""
        return {"friction": self.config.friction[0], "object_density": self.config.object_density,
                "object_mass": self.config.object_mass}

    def __call__(self, grasp: Grasp, obj) -> JudgeOutcome:
        from equigrasp.sim.pool import judge_grasps

        with Progress(len(grasp), f"shake test {obj.name}", enabled=self.progress) as progress:
            results = judge_grasps(grasp, obj, self.config, backend=self.backend, workers=self.workers,
                                   address=self.address,
                                   progress=lambda done, total: progress(done - progress.done))
        return outcome_from_shake(results)


def shake_judge(preset="default", **options) -> ShakeJudge:
    """The shake test with ``preset`` as a judge; ``options`` go to :class:`ShakeJudge`."""
    return ShakeJudge(preset, **options)

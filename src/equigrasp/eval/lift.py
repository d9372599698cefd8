"""The lift-and-shake test of parallel-jaw grasps (:mod:`equigrasp.sim.lift`) as a judge for
:func:`equigrasp.eval.evaluate`: judge ``lift`` of the registry (:mod:`equigrasp.eval.judges`)."""

from __future__ import annotations

import numpy as np

from equigrasp.eval.judge import JudgeOutcome
from equigrasp.grasp import Grasp
from equigrasp.progress import Progress


class LiftJudge:
    """``judge(grasp, obj) -> JudgeOutcome`` running the gravity-on lift test (overall verdicts only:
    it has no test directions).

    Args:
        preset: the shake-test preset whose scene (solver, contacts, object mass) the lift test
            uses (:attr:`~equigrasp.sim.lift.LiftConfig.scene`), or a LiftConfig.
        workers: processes (default: all CPUs).
        progress: print a line per object to stderr (None: for more than one grasp).
    """

    def __init__(self, preset="default", *, workers: int | None = None, progress: bool | None = None):
        from equigrasp.sim.lift import LiftConfig

        self.config = preset if isinstance(preset, LiftConfig) else LiftConfig(scene=preset)
        self.preset = self.config.scene
        self.name = f"lift:{self.preset}"
        self.workers, self.progress = workers, progress

    @property
    def physics(self) -> dict:
        """The friction and object mass of the scene's preset, for the force metrics."""
        from equigrasp.sim.config import get_preset

        shake = get_preset(self.preset)
        return {"friction": shake.friction[0], "object_density": shake.object_density,
                "object_mass": shake.object_mass}

    def __call__(self, grasp: Grasp, obj) -> JudgeOutcome:
        from equigrasp.sim.lift import lift_and_shake

        with Progress(len(grasp), f"lift test {obj.name}", enabled=self.progress) as progress:
            results = lift_and_shake(grasp, obj, self.config, workers=self.workers)
            progress(len(results))
        return JudgeOutcome(success=np.array([r.success for r in results], dtype=bool))

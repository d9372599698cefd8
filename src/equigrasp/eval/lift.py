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
        backend, workers, address: as :func:`equigrasp.sim.lift.lift_and_shake` takes them
            (default: a local process pool over all cores).
        progress: print per-grasp progress to stderr (None: for more than one grasp).
    """

    def __init__(self, preset="default", *, backend: str = "process", workers: int | None = None,
                 address: str | None = None, progress: bool | None = None):
        from equigrasp.sim.lift import LiftConfig

        self.config = preset if isinstance(preset, LiftConfig) else LiftConfig(scene=preset)
        self.preset = self.config.scene
        self.name = f"lift:{self.preset}"
        self.backend, self.workers, self.address = backend, workers, address
        self.progress = progress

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
            results = lift_and_shake(grasp, obj, self.config, backend=self.backend, workers=self.workers,
                                     address=self.address,
                                     progress=lambda done, total: progress(done - progress.done))
        return JudgeOutcome(success=np.array([r.success for r in results], dtype=bool))

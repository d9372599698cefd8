"""What the metric suite needs from a judge, and success rates computed from its verdicts.

A judge is any callable ``judge(grasp, obj) -> JudgeOutcome`` (or a (B,) boolean array, taken
as the overall verdict): the MuJoCo shake test of :mod:`equigrasp.sim` is one; tests use tiny
analytic judges. Direction names are the shake test's (:data:`equigrasp.sim.config.DIRECTIONS`):
``+x, -x, +y, -y, +z, -z``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from equigrasp.errors import require
from equigrasp.sim.config import DIRECTIONS as PUSHES

DIRECTIONS = tuple(name for name, _ in PUSHES)  # the shake test's direction names


@dataclasses.dataclass(frozen=True)
class JudgeOutcome:
    """Verdicts on B grasps.

    Attributes:
        success: (B,) bool, the overall verdict.
        direction_success: optional (B, D) bool, per test direction.
        direction_names: D names of the directions.
        displacement_m: optional (B, D) object displacement per direction (m).
        rotation_deg: optional (B, D) object rotation per direction (deg).
    """

    success: np.ndarray
    direction_success: np.ndarray | None = None
    direction_names: tuple[str, ...] = DIRECTIONS
    displacement_m: np.ndarray | None = None
    rotation_deg: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "success", np.asarray(self.success, dtype=bool).reshape(-1))
        b, d = len(self.success), len(self.direction_names)
        for name, kind in (("direction_success", bool), ("displacement_m", float),
                           ("rotation_deg", float)):
            value = getattr(self, name)
            if value is None:
                continue
            value = np.asarray(value, dtype=kind)
            require(value.shape == (b, d),
                    f"JudgeOutcome.{name} has shape {value.shape}, expected ({b}, {d}) "
                    f"for {b} grasps and directions {self.direction_names}")
            object.__setattr__(self, name, value)


Judge = Callable[[Any, Any], "JudgeOutcome | np.ndarray | Sequence[bool]"]


def as_outcome(result: Any, count: int) -> JudgeOutcome:
    """A judge's return value as a :class:`JudgeOutcome`, checked to hold ``count`` verdicts."""
    outcome = result if isinstance(result, JudgeOutcome) else JudgeOutcome(np.asarray(result))
    require(len(outcome.success) == count,
            f"the judge returned {len(outcome.success)} verdicts for {count} grasps")
    return outcome


def success_rates(outcome: JudgeOutcome) -> dict[str, Any]:
    """``success_rate`` (fraction of grasps that passed) and ``direction_rates`` (name -> fraction
    passing that direction; empty without per-direction verdicts). NaN rates for 0 grasps."""
    b = len(outcome.success)
    rate = float(outcome.success.mean()) if b else float("nan")
    directions: dict[str, float] = {}
    if outcome.direction_success is not None:
        for i, name in enumerate(outcome.direction_names):
            directions[name] = float(outcome.direction_success[:, i].mean()) if b else float("nan")
    return {"success_rate": rate, "direction_rates": directions}


def merge_outcomes(outcomes: Sequence[JudgeOutcome]) -> JudgeOutcome:
    """Concatenate outcomes (same direction names); optional fields kept only if all have them."""
    require(len(outcomes) > 0, "merge_outcomes needs at least one outcome")
    names = outcomes[0].direction_names
    require(all(o.direction_names == names for o in outcomes),
            "cannot merge outcomes with different direction names")
    fields: dict[str, Any] = {"success": np.concatenate([o.success for o in outcomes])}
    for name in ("direction_success", "displacement_m", "rotation_deg"):
        values = [getattr(o, name) for o in outcomes]
        fields[name] = np.concatenate(values) if all(v is not None for v in values) else None
    return JudgeOutcome(direction_names=names, **fields)

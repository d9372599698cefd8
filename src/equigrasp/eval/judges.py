"""The judge registry: every judge by name, built from a preset.

A judge is a class ``Judge(preset, *, progress=None, **options)`` whose instances are called as
``judge(grasps, obj) -> JudgeOutcome`` (:mod:`equigrasp.eval.judge`) and say ``name`` (written
in reports), ``preset`` and ``physics`` (the friction and object mass the force metrics use).

- ``shake``: the MuJoCo shake test, gravity off, six push directions (:mod:`equigrasp.eval.shake`);
- ``lift``: the gravity-on lift-and-shake test of parallel-jaw grasps (:mod:`equigrasp.eval.lift`).

A new judge is a module in ``eval/`` with its class, and one line in :data:`JUDGES`.
"""

from __future__ import annotations

from equigrasp.errors import UnknownNameError
from equigrasp.eval.lift import LiftJudge
from equigrasp.eval.shake import ShakeJudge

JUDGES: dict[str, type] = {"shake": ShakeJudge, "lift": LiftJudge}
DEFAULT_JUDGE = "shake"


def judge_names() -> tuple[str, ...]:
    """Registered judge names, the default (``"shake"``) first."""
    return tuple(JUDGES)


def get_judge(name: str = DEFAULT_JUDGE, preset="default", **options):
    """The judge ``name`` with ``preset``; ``options`` go to its class (e.g. ``workers``, ``progress``)."""
    if name not in JUDGES:
        raise UnknownNameError(f"unknown judge {name!r}; judges: {', '.join(judge_names())}")
    return JUDGES[name](preset, **options)

"""The judge: a MuJoCo shake test of grasps, with two documented presets (``docs/evaluation.md``).

>>> from equigrasp.sim import judge_grasps
>>> results = judge_grasps(grasps, "primitives/cylinder_r030_h120", "default")
>>> [r.success for r in results], results[0].displacements

Building blocks: :func:`build_scene` (hand + object scene), :class:`ShakeTest` (one grasp),
:func:`judge_grasps` (many, over processes or Ray), :func:`close_fingers` (close a hand onto an
object until contact), :func:`export_dexgraspbench` (files for DexGraspBench's own judge),
:func:`lift_and_shake` (a gravity-on pick-up test of parallel-jaw grasps, ACRONYM-style).
"""

from equigrasp.sim.closing import close_fingers
from equigrasp.sim.config import (
    DIRECTIONS,
    PRESETS,
    ShakeConfig,
    get_preset,
    preset_names,
    preset_record,
    stale_fields,
)
from equigrasp.sim.export import DexGraspBenchExport, export_dexgraspbench
from equigrasp.sim.lift import (
    LiftConfig,
    LiftResult,
    LiftTest,
    build_lift_scene,
    lift_and_shake,
)
from equigrasp.sim.pool import judge_grasps, judge_tasks
from equigrasp.sim.scene import Scene, build_scene
from equigrasp.sim.shake import DirectionResult, ShakeResult, ShakeTest
from equigrasp.sim.targets import ClosingRule, closing_rule

__all__ = [
    "DIRECTIONS", "PRESETS", "ClosingRule", "DexGraspBenchExport", "DirectionResult", "LiftConfig",
    "LiftResult", "LiftTest", "Scene", "build_lift_scene", "lift_and_shake",
    "ShakeConfig", "ShakeResult", "ShakeTest", "build_scene", "close_fingers", "closing_rule",
    "export_dexgraspbench", "get_preset", "judge_grasps", "judge_tasks", "preset_names",
    "preset_record", "stale_fields",
]

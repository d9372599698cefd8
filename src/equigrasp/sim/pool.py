"""Judge many grasps: serially, over a local process pool, or as Ray tasks.

One call, :func:`judge_grasps`, builds the scene once in the caller, sends it once to each
worker, and returns one :class:`~equigrasp.sim.shake.ShakeResult` per grasp, in input order.
Verdicts do not depend on the backend or on how grasps are split among workers (every grasp
starts from a reset of its own MjData; checked in the tests). The workers are those of
:func:`equigrasp.parallel.parallel_map` (backends ``"serial"``, ``"process"``, the default, and
``"ray"``); they use only MuJoCo and NumPy.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from equigrasp.errors import InvalidInputError
from equigrasp.parallel import check_backend, parallel_map
from equigrasp.sim.scene import Scene, build_scene
from equigrasp.sim.shake import ShakeResult, ShakeTest

# A grasp as the workers see it: T_object_root (4, 4), joints (K,), pregrasp (K,) | None,
# squeeze (K,) | None, T_world_object (4, 4) | None, T_object_pregrasp_root (4, 4) | None.
Task = tuple[np.ndarray, np.ndarray, "np.ndarray | None", "np.ndarray | None", "np.ndarray | None",
             "np.ndarray | None"]


def grasp_tasks(grasps, scene: Scene, T_world_object: np.ndarray | None = None) -> list[Task]:
    """Turn a :class:`~equigrasp.grasp.Grasp` batch into float64 NumPy tasks for ``scene``.

    Raises InvalidInputError if the grasps belong to another hand or use another joint order.
    """
    if grasps.hand != scene.hand_name:
        raise InvalidInputError(f"grasps are for hand {grasps.hand!r} but the scene holds {scene.hand_name!r}; "
                                "build the scene with the grasps' hand")
    if tuple(grasps.joint_names) != scene.joint_names:
        raise InvalidInputError(f"grasp joint order differs from hand {scene.hand_name!r}'s; read grasp files "
                                "with Grasp.load, which reorders joints to the hand's order")
    grasps.validate()
    T = _poses(grasps.rotation, grasps.translation)
    joints = _numpy(grasps.joints)
    pre = None if grasps.pregrasp_joints is None else _numpy(grasps.pregrasp_joints)
    squeeze = None if grasps.squeeze_joints is None else _numpy(grasps.squeeze_joints)
    placed = None if T_world_object is None else np.asarray(T_world_object, np.float64)
    T_pre = (None if grasps.pregrasp_rotation is None
             else _poses(grasps.pregrasp_rotation, grasps.pregrasp_translation))
    return [(T[i], joints[i], None if pre is None else pre[i], None if squeeze is None else squeeze[i], placed,
             None if T_pre is None else T_pre[i]) for i in range(len(grasps))]


def judge_grasps(grasps, obj, config="default", *, hand=None, backend: str = "process",
                 workers: int | None = None, address: str | None = None,
                 start_method: str | None = None, T_world_object: np.ndarray | None = None,
                 progress: Callable[[int, int], None] | None = None) -> list[ShakeResult]:
    """Shake-test every grasp of ``grasps`` on ``obj``.

    Args:
        grasps: a :class:`~equigrasp.grasp.Grasp` batch (B grasps of one hand, object frame).
        obj: the ObjectModel or built-in object id the grasps are expressed on.
        config: preset name or :class:`~equigrasp.sim.config.ShakeConfig`.
        hand: HandModel to use (default: ``get_hand(grasps.hand)``).
        backend: ``"serial"``, ``"process"`` or ``"ray"``.
        workers: processes (``"process"``; default: the CPUs this process may use) or tasks in
            flight (``"ray"``; default: the cluster's CPUs).
        address: Ray cluster address; None runs Ray locally.
        start_method: multiprocessing start method for ``"process"`` (default: fork on Linux,
            else spawn).
        T_world_object: (4, 4) where object and grasps are placed in the world (identity).
        progress: called as ``progress(done, total)`` after each finished grasp.

    Returns:
        B results in input order.
    """
    check_backend(backend)
    from equigrasp.hands import get_hand

    scene = build_scene(hand if hand is not None else get_hand(grasps.hand), obj, config)
    return judge_tasks(scene, grasp_tasks(grasps, scene, T_world_object), backend=backend, workers=workers,
                       address=address, start_method=start_method, progress=progress)


def judge_tasks(scene: Scene, tasks: Sequence[Task], *, backend: str = "process", workers: int | None = None,
                address: str | None = None, start_method: str | None = None,
                progress: Callable[[int, int], None] | None = None) -> list[ShakeResult]:
    """Judge prepared :data:`Task` tuples in ``scene`` with the chosen backend (see :func:`judge_grasps`)."""
    return parallel_map(_judge, tasks, setup=ShakeTest, setup_args=(scene,), backend=backend, workers=workers,
                        address=address, start_method=start_method, progress=progress)


def _judge(judge: ShakeTest, task: Task) -> ShakeResult:
    T_object_root, joints, pregrasp, squeeze, placed, T_pre = task
    return judge(T_object_root, joints, pregrasp_joints=pregrasp, squeeze_joints=squeeze, T_world_object=placed,
                 T_object_pregrasp_root=T_pre)


def _poses(rotation, translation) -> np.ndarray:
    """(B, 4, 4) float64 poses from (B, 3, 3) rotations and (B, 3) translations (tensors)."""
    T = np.tile(np.eye(4), (len(rotation), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = _numpy(rotation), _numpy(translation)
    return T


def _numpy(tensor) -> np.ndarray:
    return tensor.detach().cpu().double().numpy()

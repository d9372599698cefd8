"""Write ShadowHand grasps in DexGraspBench's own format, to be checked by that independent judge.

DexGraspBench (the BODex authors' MuJoCo benchmark) reads one ``.npy`` file per grasp holding a
pickled dict (NumPy's own ``np.save`` of a dict; writing that format needs pickling, equigrasp
never reads such files from users):

* ``obj_path``: a folder laid out as MeshProcess writes it: ``info/simplified.json`` (``mass``,
  ``density``, ``scale``; DexGraspBench rescales the density to its fixed 0.1 kg from these),
  ``urdf/meshes/convex_piece_<i>.obj`` (the convex collision parts) and ``mesh/simplified.obj``;
* ``obj_pose``: (7,) object pose in its world, xyz + wxyz quaternion (identity here: the world
  frame is the object frame of the grasps); ``obj_scale``: 1.0 (meshes are written in metres);
* ``pregrasp_qpos``, ``grasp_qpos``, ``squeeze_qpos``: (29,) each: root xyz (m), root wxyz
  quaternion, then 22 joints ``rh_FFJ4..1, rh_MFJ4..1, rh_RFJ4..1, rh_LFJ5..1, rh_THJ5..1``.

Frame and joint mapping from equigrasp's gymnasium ShadowHand (root ``robot0:hand mount``) to
DexGraspBench's Menagerie hand (no wrist joints; root = the ``rh_palm`` frame moved by -0.034 m
along palm z):

* root pose = ``T_object_palm(wrist joints) @ Trans(0, 0, -0.034)``, i.e. the wrist angles are
  folded into the root pose; at zero wrist angles ``T_mount_root = Trans(0, 0.010, 0.256)``;
* gymnasium ``XXJk`` is Menagerie ``rh_XXJ(k+1)``; signs flip for ``FFJ3, MFJ3, THJ1, THJ0``
  (gymnasium names); the order is already equigrasp's order without ``WRJ1, WRJ0``.

Pregrasp and squeeze come from the grasp file when it has them, else from the preset's rule
(0.9 and 1.1 relative to the open pose, which for Shadow is DexGraspBench's own baseline
``0.9 q`` / ``1.1 q``).

The way back, for judging DexGraspBench's own grasps with equigrasp's judge
(``bench/dexgraspbench_agreement.py``): :func:`dexgraspbench_to_shadow` (wrist joints at zero, the
root pose carries the wrist) and :func:`read_object_folder` (a MeshProcess folder as an
ObjectModel whose convex parts are the folder's pieces).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import torch

from equigrasp._io import atomic_path
from equigrasp.errors import InvalidInputError
from equigrasp.sim.config import ShakeConfig, get_preset
from equigrasp.sim.scene import mujoco_volume
from equigrasp.sim.targets import closing_rule

PALM_LINK = "robot0:palm"
PALM_TO_ROOT_Z = -0.034  # DexGraspBench's root: rh_palm shifted along palm z
# DexGraspBench joint order, written as the gymnasium joint each value comes from and its sign
_FINGERS = [(f, j) for f in ("FF", "MF", "RF") for j in (3, 2, 1, 0)]
_JOINTS = [f"robot0:{f}J{j}" for f, j in _FINGERS] + [f"robot0:LFJ{j}" for j in (4, 3, 2, 1, 0)] \
    + [f"robot0:THJ{j}" for j in (4, 3, 2, 1, 0)]
_FLIPPED = {"robot0:FFJ3", "robot0:MFJ3", "robot0:THJ1", "robot0:THJ0"}
DEXGRASPBENCH_JOINTS: tuple[str, ...] = tuple(
    f"rh_{n[7:9]}J{int(n[-1]) + 1}" for n in _JOINTS)  # rh_FFJ4 ... rh_THJ1


@dataclass(frozen=True)
class DexGraspBenchExport:
    """What :func:`export_dexgraspbench` wrote.

    Attributes:
        object_dir: the MeshProcess-style object folder (``obj_path`` in every grasp file).
        grasp_files: one ``.npy`` per grasp, ``<out_dir>/graspdata/<object>/<i>.npy``.
    """

    object_dir: Path
    grasp_files: tuple[Path, ...]


def export_dexgraspbench(grasps, obj, out_dir, *, config: str | ShakeConfig = "dexgraspbench",
                         hand=None) -> DexGraspBenchExport:
    """Write ShadowHand ``grasps`` on ``obj`` in DexGraspBench's format under ``out_dir``.

    Args:
        grasps: a :class:`~equigrasp.grasp.Grasp` batch of hand ``"shadow"`` (object frame).
        obj: the ObjectModel (or built-in object id) the grasps are expressed on.
        out_dir: folder to write ``object/<name>/...`` and ``graspdata/<name>/<i>.npy`` into.
        config: preset whose ``pregrasp_scale`` / ``squeeze_scale`` make pregrasp and squeeze
            targets for grasps without their own.
        hand: the ShadowHand model (default ``get_hand("shadow")``).

    Returns:
        The folders and files written (existing files of the same names are replaced).
    """
    from equigrasp.hands import get_hand
    from equigrasp.objects import load_object

    if grasps.hand != "shadow":
        raise InvalidInputError(f"DexGraspBench export supports the shadow hand only, got {grasps.hand!r}")
    hand = hand or get_hand("shadow")
    obj = load_object(obj) if isinstance(obj, str) else obj
    grasps.validate(hand.joint_limits)
    if tuple(grasps.joint_names) != tuple(hand.joint_names):
        raise InvalidInputError("grasp joint order differs from the shadow hand's; read files with Grasp.load")
    config = get_preset(config)
    out_dir = Path(out_dir)
    name = _safe_name(obj.name)
    object_dir = write_object_folder(obj, out_dir / "object" / name)
    vectors = dexgraspbench_vectors(hand, grasps, config)
    files = []
    for i in range(len(grasps)):
        record = {
            "obj_path": str(object_dir.resolve()),
            "obj_pose": np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
            "obj_scale": 1.0,
            **{key: vectors[key][i] for key in ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos")},
        }
        path = out_dir / "graspdata" / name / f"{i}.npy"
        with atomic_path(path) as tmp, open(tmp, "wb") as stream:
            np.save(stream, record, allow_pickle=True)  # DexGraspBench's format is a pickled dict
        files.append(path)
    return DexGraspBenchExport(object_dir=object_dir, grasp_files=tuple(files))


def dexgraspbench_vectors(hand, grasps, config: ShakeConfig) -> dict[str, np.ndarray]:
    """(B, 29) ``pregrasp_qpos``, ``grasp_qpos``, ``squeeze_qpos`` of ``grasps`` (see module doc)."""
    joints = grasps.joints.detach().cpu().double().numpy()
    rule = closing_rule(hand)
    pre = (np.stack([rule.targets(q, config.pregrasp_scale) for q in joints])
           if grasps.pregrasp_joints is None else grasps.pregrasp_joints.detach().cpu().double().numpy())
    squeeze = (np.stack([rule.targets(q, config.squeeze_scale) for q in joints])
               if grasps.squeeze_joints is None else grasps.squeeze_joints.detach().cpu().double().numpy())
    rotation = grasps.rotation.detach().cpu().double()
    translation = grasps.translation.detach().cpu().double()
    pose = {key: (rotation, translation) for key in ("grasp_qpos", "squeeze_qpos")}
    pose["pregrasp_qpos"] = ((rotation, translation) if grasps.pregrasp_rotation is None else
                             (grasps.pregrasp_rotation.detach().cpu().double(),
                              grasps.pregrasp_translation.detach().cpu().double()))
    return {key: shadow_to_dexgraspbench(hand, *pose[key], torch.from_numpy(q))
            for key, q in (("pregrasp_qpos", pre), ("grasp_qpos", joints), ("squeeze_qpos", squeeze))}


def shadow_to_dexgraspbench(hand, rotation: torch.Tensor, translation: torch.Tensor,
                            joints: torch.Tensor) -> np.ndarray:
    """(B, 29) DexGraspBench vectors from equigrasp ShadowHand poses.

    Args:
        rotation: (B, 3, 3), translation: (B, 3): T_object_root (root ``robot0:hand mount``).
        joints: (B, 24) in equigrasp's Shadow joint order.
    """
    T_object_palm = hand.forward_kinematics(rotation, translation, joints)[:, hand.link_index(PALM_LINK)]
    T_object_root = T_object_palm.clone()
    T_object_root[:, :3, 3] = T_object_palm[:, :3, 3] + PALM_TO_ROOT_Z * T_object_palm[:, :3, 2]
    out = np.zeros((len(joints), 29))
    out[:, :3] = T_object_root[:, :3, 3].numpy()
    for b in range(len(joints)):
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T_object_root[b, :3, :3].numpy()).ravel())
        out[b, 3:7] = quat
    index = [hand.joint_names.index(n) for n in _JOINTS]
    signs = np.array([-1.0 if n in _FLIPPED else 1.0 for n in _JOINTS])
    out[:, 7:] = joints.numpy()[:, index] * signs
    return out


def dexgraspbench_to_shadow(hand, vectors: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The inverse of :func:`shadow_to_dexgraspbench`, with the wrist joints at zero.

    Args:
        vectors: (B, 29) DexGraspBench ``*_qpos`` vectors (object frame: ``obj_pose`` identity).

    Returns:
        rotation (B, 3, 3) and translation (B, 3) of T_object_root (root ``robot0:hand mount``),
        joints (B, 24) in equigrasp's Shadow order (float32, as grasps are stored).
    """
    vectors = np.asarray(vectors, np.float64).reshape(-1, 29)
    zero = torch.zeros(1, hand.dof, dtype=torch.float64)
    T_mount_palm = hand.forward_kinematics(torch.eye(3, dtype=torch.float64)[None], torch.zeros(1, 3, dtype=torch.float64),
                                           zero)[0, hand.link_index(PALM_LINK)].numpy()
    T_palm_mount = np.linalg.inv(T_mount_palm)
    T = np.tile(np.eye(4), (len(vectors), 1, 1))
    for b, v in enumerate(vectors):
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, v[3:7] / np.linalg.norm(v[3:7]))
        T[b, :3, :3] = R.reshape(3, 3)
        T[b, :3, 3] = v[:3] - PALM_TO_ROOT_Z * T[b, :3, 2]  # back from DexGraspBench's root to the palm
    T = T @ T_palm_mount
    joints = np.zeros((len(vectors), hand.dof))
    index = [hand.joint_names.index(n) for n in _JOINTS]
    signs = np.array([-1.0 if n in _FLIPPED else 1.0 for n in _JOINTS])
    joints[:, index] = vectors[:, 7:] * signs
    return (torch.from_numpy(T[:, :3, :3]).float(), torch.from_numpy(T[:, :3, 3]).float(),
            torch.from_numpy(joints).float())


def read_object_folder(folder, scale: float = 1.0, *, name: str | None = None):
    """An ObjectModel from a MeshProcess folder (``mesh/simplified.obj`` and the convex pieces
    ``urdf/meshes/*.obj``), scaled by ``scale`` as DexGraspBench scales it (``obj_scale``)."""
    import trimesh

    from equigrasp.objects import ObjectModel

    folder = Path(folder)

    def load(path: Path) -> trimesh.Trimesh:
        mesh = trimesh.load(path, force="mesh", process=False)
        return trimesh.Trimesh(vertices=np.asarray(mesh.vertices) * scale, faces=mesh.faces, process=False)

    pieces = [load(p) for p in sorted((folder / "urdf" / "meshes").glob("*.obj"))]
    if not pieces:
        raise InvalidInputError(f"{folder} has no convex pieces under urdf/meshes/")
    mesh = load(folder / "mesh" / "simplified.obj")
    return ObjectModel(name or f"dexgraspbench/{folder.name}", mesh, shipped_parts=pieces)


def write_object_folder(obj, folder: Path) -> Path:
    """Write ``obj`` as MeshProcess lays objects out (see the module doc); returns ``folder``."""
    folder = Path(folder)
    parts = obj.convex_parts()
    volume = sum(mujoco_volume(p) for p in parts)
    density = 1000.0
    info = {"mass": density * volume, "density": density, "scale": 1.0}
    _write_text(folder / "info" / "simplified.json", json.dumps(info, indent=2))
    for i, part in enumerate(parts):
        _write_text(folder / "urdf" / "meshes" / f"convex_piece_{i}.obj", part.export(file_type="obj"))
    _write_text(folder / "mesh" / "simplified.obj", obj.mesh.export(file_type="obj"))
    return folder


def _write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "object"

"""DexGraspBench export: file layout, the 29-value vectors, and the Shadow frame / joint mapping.

The expected values are computed here independently of equigrasp.sim.export: joints from the
name and sign table of docs/evaluation.md, root poses from MuJoCo's own forward kinematics.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand
from equigrasp.sim import export_dexgraspbench

OBJECT = "primitives/box_x060_y060_z060"
# DexGraspBench order and the gymnasium joint each entry comes from (sign -1: flipped)
TABLE = [("FFJ3", -1), ("FFJ2", 1), ("FFJ1", 1), ("FFJ0", 1), ("MFJ3", -1), ("MFJ2", 1), ("MFJ1", 1),
         ("MFJ0", 1), ("RFJ3", 1), ("RFJ2", 1), ("RFJ1", 1), ("RFJ0", 1), ("LFJ4", 1), ("LFJ3", 1),
         ("LFJ2", 1), ("LFJ1", 1), ("LFJ0", 1), ("THJ4", 1), ("THJ3", 1), ("THJ2", 1), ("THJ1", -1),
         ("THJ0", -1)]


def _grasps(hand, wrist):
    generator = torch.Generator().manual_seed(0)
    lo, hi = hand.joint_limits[:, 0].double(), hand.joint_limits[:, 1].double()
    joints = lo + (hi - lo) * torch.rand(2, hand.dof, generator=generator, dtype=torch.float64)
    joints[:, :2] = torch.tensor(wrist, dtype=torch.float64)
    angle = torch.tensor(0.7, dtype=torch.float64)
    c, s = torch.cos(angle), torch.sin(angle)
    rotation = torch.stack([torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=torch.float64)] * 2)
    translation = torch.tensor([[0.01, -0.12, -0.3], [0.02, 0.1, -0.25]], dtype=torch.float64)
    pregrasp = joints * 0.8  # the second file's own pregrasp / squeeze must be kept as given
    return Grasp("shadow", rotation, translation, joints, hand.joint_names,
                 pregrasp_joints=pregrasp, squeeze_joints=joints * 1.05)


def _read(path):
    # allow_pickle only for a file this test has just written (DexGraspBench's format is a pickled dict)
    return np.load(path, allow_pickle=True).item()


def _palm_pose_mujoco(hand, T_object_root, joints):
    """T_object_palm from MuJoCo's kinematics of the hand alone (root at the identity)."""
    model = hand.mj_model
    data = mujoco.MjData(model)
    for name, value in zip(hand.joint_names, joints):
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_kinematics(model, data)
    palm = model.body("robot0:palm").id
    T_root_palm = np.eye(4)
    T_root_palm[:3, :3], T_root_palm[:3, 3] = data.xmat[palm].reshape(3, 3), data.xpos[palm]
    return T_object_root @ T_root_palm


@pytest.mark.parametrize("wrist", [(0.0, 0.0), (-0.3, 0.25)])
def test_export_writes_dexgraspbench_files(tmp_path, wrist):
    hand = get_hand("shadow")
    grasps = _grasps(hand, wrist)
    written = export_dexgraspbench(grasps, OBJECT, tmp_path)
    assert len(written.grasp_files) == 2
    info = json.loads((written.object_dir / "info" / "simplified.json").read_text())
    assert info["scale"] == 1.0 and info["mass"] == pytest.approx(info["density"] * 0.06 ** 3, rel=1e-6)
    assert (written.object_dir / "urdf" / "meshes" / "convex_piece_0.obj").is_file()
    assert (written.object_dir / "mesh" / "simplified.obj").is_file()
    names = list(hand.joint_names)
    for b, path in enumerate(written.grasp_files):
        record = _read(path)
        assert set(record) == {"obj_path", "obj_pose", "obj_scale", "pregrasp_qpos", "grasp_qpos", "squeeze_qpos"}
        assert record["obj_path"] == str(written.object_dir.resolve())
        assert np.array_equal(record["obj_pose"], [0, 0, 0, 1, 0, 0, 0]) and record["obj_scale"] == 1.0
        q = grasps.joints[b].numpy()
        expected = np.array([sign * q[names.index(f"robot0:{joint}")] for joint, sign in TABLE])
        vector = record["grasp_qpos"]
        assert vector.shape == (29,) and np.allclose(vector[7:], expected, atol=1e-12)
        assert np.allclose(record["pregrasp_qpos"][7:], 0.8 * expected, atol=1e-12)
        assert np.allclose(record["squeeze_qpos"][7:], 1.05 * expected, atol=1e-12)
        # root: the palm frame moved -0.034 m along palm z (wrist folded into the root pose)
        T_object_root = np.eye(4)
        T_object_root[:3, :3], T_object_root[:3, 3] = grasps.rotation[b].numpy(), grasps.translation[b].numpy()
        T_palm = _palm_pose_mujoco(hand, T_object_root, q)
        root_position = T_palm[:3, 3] - 0.034 * T_palm[:3, 2]
        assert np.allclose(vector[:3], root_position, atol=1e-6)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, vector[3:7])
        assert np.allclose(R.reshape(3, 3), T_palm[:3, :3], atol=1e-6)
        if wrist == (0.0, 0.0):  # REFERENCE: T_mount_root = translation (0, 0.010, 0.256)
            assert np.allclose(vector[:3], T_object_root[:3, :3] @ [0, 0.010, 0.256] + T_object_root[:3, 3], atol=1e-6)


def test_default_pregrasp_and_squeeze_are_dexgraspbench_baseline(tmp_path):
    hand = get_hand("shadow")
    g = _grasps(hand, (0.0, 0.0))
    bare = Grasp("shadow", g.rotation, g.translation, g.joints, g.joint_names)
    record = _read(export_dexgraspbench(bare[0], OBJECT, tmp_path).grasp_files[0])
    assert np.allclose(record["pregrasp_qpos"][7:], 0.9 * record["grasp_qpos"][7:], atol=1e-12)
    assert np.allclose(record["squeeze_qpos"][7:], 1.1 * record["grasp_qpos"][7:], atol=1e-12)
    assert np.allclose(record["pregrasp_qpos"][:7], record["grasp_qpos"][:7])


def test_a_grasps_own_pregrasp_root_pose_is_exported_and_read_back(tmp_path):
    from equigrasp.sim.export import dexgraspbench_to_shadow

    hand = get_hand("shadow")
    g = _grasps(hand, (0.0, 0.0))
    back = g.translation + g.rotation @ torch.tensor([0.0, 0.015, 0.0], dtype=g.rotation.dtype)  # 15 mm off the palm
    moving = Grasp("shadow", g.rotation, g.translation, g.joints, g.joint_names,
                   pregrasp_rotation=g.rotation, pregrasp_translation=back)
    record = _read(export_dexgraspbench(moving[0], OBJECT, tmp_path).grasp_files[0])
    assert np.linalg.norm(record["pregrasp_qpos"][:3] - record["grasp_qpos"][:3]) == pytest.approx(0.015, abs=1e-6)
    assert np.allclose(record["squeeze_qpos"][:7], record["grasp_qpos"][:7])
    rotation, translation, _ = dexgraspbench_to_shadow(hand, record["pregrasp_qpos"][None])
    assert np.allclose(translation[0].numpy(), back[0].numpy(), atol=1e-6)
    assert np.allclose(rotation[0].numpy(), g.rotation[0].numpy(), atol=1e-6)


def test_export_refuses_other_hands(tmp_path):
    hand = get_hand("shadow")
    g = _grasps(hand, (0.0, 0.0))
    with pytest.raises(InvalidInputError, match="shadow"):
        export_dexgraspbench(Grasp("allegro", g.rotation, g.translation, g.joints, g.joint_names), OBJECT, tmp_path)


def test_import_inverts_export_with_the_wrist_folded(tmp_path):
    from equigrasp.sim.export import dexgraspbench_to_shadow, read_object_folder, shadow_to_dexgraspbench

    hand = get_hand("shadow")
    grasps = _grasps(hand, (-0.3, 0.25))
    vectors = shadow_to_dexgraspbench(hand, grasps.rotation, grasps.translation, grasps.joints)
    rotation, translation, joints = dexgraspbench_to_shadow(hand, vectors)
    assert torch.all(joints[:, :2] == 0)  # the wrist comes back folded into the root pose
    again = shadow_to_dexgraspbench(hand, rotation.double(), translation.double(), joints.double())
    assert np.allclose(again[:, :3], vectors[:, :3], atol=1e-6)
    assert np.allclose(np.abs(np.sum(again[:, 3:7] * vectors[:, 3:7], axis=1)), 1.0, atol=1e-6)
    assert np.allclose(again[:, 7:], vectors[:, 7:], atol=1e-6)
    # every finger link ends where it was: only the forearm and wrist move
    before = hand.forward_kinematics(grasps.rotation, grasps.translation, grasps.joints)
    after = hand.forward_kinematics(rotation.double(), translation.double(), joints.double())
    fingers = [hand.link_index(n) for n in hand.link_names if n not in ("robot0:hand mount", "robot0:forearm",
                                                                       "robot0:wrist")]
    assert torch.allclose(before[:, fingers, :3, 3], after[:, fingers, :3, 3], atol=1e-6)
    # an exported object folder reads back as the same convex pieces, scaled
    folder = export_dexgraspbench(grasps, OBJECT, tmp_path).object_dir
    obj = read_object_folder(folder, 2.0, name="dexgraspbench/box")
    assert obj.name == "dexgraspbench/box" and len(obj.convex_parts()) == 1
    assert np.allclose(obj.extents, 2 * 0.06, atol=1e-6)

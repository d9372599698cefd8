"""ACRONYM importer on an .h5 fixture in ACRONYM's layout (acronym_tools/acronym.py)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from equigrasp.data.importers import import_grasps
from equigrasp.data.importers.acronym import acronym_object
from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand
from extras import needs_hand


def write_acronym(path, transforms, success, configuration=(0.04,), gripper=b"panda"):
    with h5py.File(path, "w") as f:
        f["grasps/transforms"] = transforms
        f["grasps/qualities/flex/object_in_gripper"] = np.asarray(success, dtype=np.float64)
        f["grasps/qualities/flex/object_motion_during_shaking_linear"] = np.zeros(len(success))
        f["gripper/configuration"] = np.asarray(configuration)
        f["gripper/type"] = gripper
        f["object/file"] = b"meshes/Mug/10f6e09036350e92b3f21f1137c3c347.obj"
        f["object/scale"] = 0.0123
        f["object/com"] = np.zeros(3)
        f["object/mass"] = 0.2
        f["object/friction"] = 1.0


def random_transforms(n, seed=2):
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.2, 0.2, (n, 3))
    return T


@needs_hand("panda")
def test_gripper_frame_maps_to_panda_hand(tmp_path):
    T = random_transforms(6)
    path = tmp_path / "Mug_10f6e09036350e92b3f21f1137c3c347_0.0123.h5"
    write_acronym(path, T, [1, 0, 1, 1, 0, 0])
    grasps = import_grasps("acronym", path)
    g = grasps["Mug_10f6e09036350e92b3f21f1137c3c347_0.0123"]
    assert g.hand == "panda" and len(g) == 6
    assert torch.equal(g.scores, torch.tensor([1.0, 0.0, 1.0, 1.0, 0.0, 0.0]))
    assert torch.allclose(g.joints, torch.full((6, 2), 0.04))
    hand = get_hand("panda")
    links = hand.forward_kinematics(g.rotation.double(), g.translation.double(), g.joints.double())
    T_t = torch.as_tensor(T)
    for name, sign in (("left_finger", -1.0), ("right_finger", 1.0)):
        p_object = links[:, hand.link_index(name), :3, 3]
        p_gripper = ((p_object - T_t[:, :3, 3])[:, None] @ T_t[:, :3, :3])[:, 0]  # R^T (p - t)
        # ACRONYM fingers lie on the gripper's x axis, +-0.04 apart at full opening, at the base z.
        assert torch.allclose(p_gripper[:, 0], torch.full((6,), sign * 0.04, dtype=torch.float64), atol=1e-6)
        assert float(p_gripper[:, 1].abs().max()) < 1e-6
        assert torch.allclose(p_gripper[:, 2], torch.full((6,), 0.0584, dtype=torch.float64), atol=1e-6)
    # approach +z of both frames agrees, and the hand origin is the gripper origin.
    assert torch.allclose(g.rotation[:, :, 2].double(), T_t[:, :3, 2], atol=1e-6)
    assert torch.allclose(g.translation.double(), T_t[:, :3, 3], atol=1e-6)
    assert acronym_object(path) == ("meshes/Mug/10f6e09036350e92b3f21f1137c3c347.obj", 0.0123)


@needs_hand("panda")
def test_configuration_sets_both_fingers_and_is_clipped(tmp_path):
    write_acronym(tmp_path / "a.h5", random_transforms(2), [1, 0], configuration=(0.03,))
    assert torch.allclose(import_grasps("acronym", tmp_path / "a.h5")["a"].joints, torch.full((2, 2), 0.03))
    write_acronym(tmp_path / "b.h5", random_transforms(2), [1, 0], configuration=(0.05,))
    assert torch.allclose(import_grasps("acronym", tmp_path / "b.h5")["b"].joints, torch.full((2, 2), 0.04))
    with pytest.raises(InvalidInputError, match="finger_joint1"):
        import_grasps("acronym", tmp_path / "b.h5", out_of_range="error")


@needs_hand("panda")
def test_folder_of_files(tmp_path):
    write_acronym(tmp_path / "Cup_1_0.02.h5", random_transforms(3, 3), [1, 1, 0])
    write_acronym(tmp_path / "Bowl_2_0.01.h5", random_transforms(2, 4), [0, 1])
    (tmp_path / "notes.txt").write_text("ignored")
    grasps = import_grasps("acronym", tmp_path)
    assert {k: len(v) for k, v in grasps.items()} == {"Bowl_2_0.01": 2, "Cup_1_0.02": 3}


@pytest.mark.parametrize("kind", ["garbage", "missing-success", "not-homogeneous", "nan", "robotiq"])
def test_corrupt_files(tmp_path, kind):
    path = tmp_path / "bad.h5"
    T = random_transforms(2)
    if kind == "garbage":
        path.write_bytes(b"\x89HDF not really")
    elif kind == "missing-success":
        with h5py.File(path, "w") as f:
            f["grasps/transforms"] = T
    elif kind == "not-homogeneous":
        T[0, 3, 0] = 1.0
        write_acronym(path, T, [1, 0])
    elif kind == "nan":
        T[1, 0, 3] = np.nan
        write_acronym(path, T, [1, 0])
    else:
        write_acronym(path, T, [1, 0], gripper=b"robotiq_2f_85")
    with pytest.raises(InvalidInputError):
        import_grasps("acronym", path)

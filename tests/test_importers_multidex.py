"""MultiDex / GenDexGrasp, Scene-Diffuser and DexGraspAnything importers on .pt fixtures written
with torch.save in each source's own layout."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from equigrasp.data.importers import import_grasps
from equigrasp.data.importers._common import URDF_SHADOW_JOINTS
from equigrasp.errors import InvalidInputError
from equigrasp.hands import get_hand

# sr_grasp URDF forearm -> wrist joint origin at zero wrist angles: (0, 0.010, 0.256) of gym's
# wrist in the mount, less the forearm's (0, 0.020, 0.043) in the mount (REFERENCE.md).
WRIST_IN_FOREARM = torch.tensor([0.0, -0.010, 0.213], dtype=torch.float64)


def urdf_joints(**values) -> torch.Tensor:
    """(24,) URDF-order joints, all within gym's limits after the map unless overridden."""
    q = {n: 0.1 for n in URDF_SHADOW_JOINTS}
    q.update({"THJ1": 0.3, "WRJ2": 0.0, "WRJ1": 0.0})  # gym THJ0 = -THJ1 lies in [-1.571, 0]
    q.update(values)
    return torch.tensor([q[n] for n in URDF_SHADOW_JOINTS], dtype=torch.float64)


def pose_vector(R: np.ndarray, t: np.ndarray, q_urdf: torch.Tensor) -> torch.Tensor:
    """MultiDex q33: translation, first two columns of R, 24 URDF joints."""
    d6 = np.concatenate([R[:, 0], R[:, 1]])
    return torch.cat([torch.as_tensor(t), torch.as_tensor(d6), q_urdf]).float()


@pytest.fixture()
def poses():
    rng = np.random.default_rng(1)
    Rs = Rotation.random(4, random_state=rng).as_matrix()
    ts = rng.uniform(-0.3, 0.3, (4, 3))
    return Rs, ts


def wrist_positions(g):
    hand = get_hand("shadow")
    T = hand.forward_kinematics(g.rotation.double(), g.translation.double(), g.joints.double())
    return T[:, hand.link_index("robot0:wrist"), :3, 3], T[:, hand.link_index("robot0:wrist"), :3, :3]


def test_multidex_forearm_offset_and_joint_signs(tmp_path, poses):
    Rs, ts = poses
    q = urdf_joints(FFJ4=0.15, MFJ4=-0.2, RFJ4=0.25, LFJ5=0.5, THJ2=0.2, THJ1=0.4, WRJ2=0.1, WRJ1=-0.3)
    meta = [(pose_vector(R, t, q), "sem-Mug" if i < 3 else "contactdb-apple") for i, (R, t) in enumerate(zip(Rs, ts))]
    torch.save({"info": {"num_per_object": 3}, "metadata": meta}, tmp_path / "shadowhand.pt")
    grasps = import_grasps("multidex", tmp_path / "shadowhand.pt")
    assert sorted(grasps) == ["contactdb-apple", "sem-Mug"] and len(grasps["sem-Mug"]) == 3
    g = grasps["sem-Mug"]
    names = g.joint_names
    expected = {"robot0:WRJ1": 0.1, "robot0:WRJ0": -0.3, "robot0:FFJ3": -0.15, "robot0:MFJ3": 0.2,
                "robot0:RFJ3": 0.25, "robot0:LFJ4": 0.5, "robot0:THJ1": -0.2, "robot0:THJ0": -0.4,
                "robot0:FFJ2": 0.1, "robot0:THJ4": 0.1}
    for name, value in expected.items():
        assert torch.allclose(g.joints[:, names.index(name)], torch.tensor(value)), name
    g.validate(get_hand("shadow").joint_limits)
    wrist, _ = wrist_positions(g)
    for i in range(3):
        ref = torch.as_tensor(Rs[i]) @ WRIST_IN_FOREARM + torch.as_tensor(ts[i])
        assert float((wrist[i] - ref).abs().max()) < 1e-5
        assert float((g.rotation[i].double() - torch.as_tensor(Rs[i])).abs().max()) < 1e-5


def test_non_orthogonal_6d_is_orthogonalised_symmetrically(tmp_path, poses):
    Rs, ts = poses
    v = pose_vector(Rs[0], ts[0], urdf_joints())
    v[3:6] *= 2.0  # unnormalised first column
    v[6:9] += 0.05 * v[3:6]  # skewed second column
    torch.save({"info": {}, "metadata": [(v, "o")]}, tmp_path / "m.pt")
    R = import_grasps("multidex", tmp_path / "m.pt")["o"].rotation[0].double()
    assert float((R.T @ R - torch.eye(3, dtype=R.dtype)).abs().max()) < 1e-5
    assert float(torch.linalg.det(R)) > 0.999
    x, y = torch.nn.functional.normalize(v[3:6].double(), dim=0), torch.nn.functional.normalize(v[6:9].double(), dim=0)
    # symmetric: the bisector of the raw columns is kept and both columns deviate equally.
    assert abs(float(R[:, 0] @ x) - float(R[:, 1] @ y)) < 1e-6


def test_scene_diffuser_variant_undoes_cloud_rotation(tmp_path, poses):
    Rs, ts = poses
    q = urdf_joints()
    torch.save({"info": {}, "metadata": [(pose_vector(Rs[0], ts[0], q), "obj")]}, tmp_path / "a.pt")
    R_o = Rotation.from_euler("zyx", [0.7, -0.4, 1.9]).as_matrix()
    moved = pose_vector(R_o @ Rs[0], R_o @ ts[0], q)
    torch.save({"info": {}, "metadata": [(moved, torch.as_tensor(R_o).float(), "obj")]}, tmp_path / "b.pt")
    a = import_grasps("multidex", tmp_path / "a.pt")["obj"]
    b = import_grasps("multidex", tmp_path / "b.pt")["obj"]
    assert torch.allclose(a.rotation, b.rotation, atol=1e-5)
    assert torch.allclose(a.translation, b.translation, atol=1e-5)
    assert torch.equal(a.joints, b.joints)


def test_wider_source_ranges_clip_drop_error(tmp_path, poses):
    Rs, ts = poses
    meta = [(pose_vector(Rs[0], ts[0], urdf_joints(WRJ2=0.4, FFJ4=0.43)), "o"),
            (pose_vector(Rs[1], ts[1], urdf_joints()), "o")]
    torch.save({"info": {}, "metadata": meta}, tmp_path / "w.pt")
    g = import_grasps("multidex", tmp_path / "w.pt")["o"]
    names = g.joint_names
    assert abs(float(g.joints[0, names.index("robot0:WRJ1")]) - 0.14) < 1e-6
    assert abs(float(g.joints[0, names.index("robot0:FFJ3")]) + 0.349) < 1e-6
    g.validate(get_hand("shadow").joint_limits)
    assert len(import_grasps("multidex", tmp_path / "w.pt", out_of_range="drop")["o"]) == 1
    with pytest.raises(InvalidInputError, match="robot0:WRJ1"):
        import_grasps("multidex", tmp_path / "w.pt", out_of_range="error")


def test_dexgraspanything_forearm_is_R_b(tmp_path, poses):
    Rs, ts = poses
    q = urdf_joints(FFJ4=0.2)
    meta = [{"rotations": torch.as_tensor(R).float(), "translations": torch.as_tensor(b).float(),
             "joint_positions": q.float(), "object_name": "core-bottle-1", "scale": 0.08}
            for R, b in zip(Rs, ts)]
    meta.append(dict(meta[0], scale=0.12))
    torch.save({"info": {"dataset": "DexGraspNet"}, "metadata": meta}, tmp_path / "DexGraspNet.pt")
    grasps = import_grasps("dexgraspanything", tmp_path)
    assert sorted(grasps) == ["core-bottle-1-scale0.0800", "core-bottle-1-scale0.1200"]
    g = grasps["core-bottle-1-scale0.0800"]
    assert len(g) == 4
    assert torch.allclose(g.joints[:, g.joint_names.index("robot0:FFJ3")], torch.tensor(-0.2))
    wrist, _ = wrist_positions(g)
    for i, (R, b) in enumerate(zip(Rs, ts)):
        forearm = torch.as_tensor(R @ b)
        ref = torch.as_tensor(R) @ WRIST_IN_FOREARM + forearm
        assert float((wrist[i] - ref).abs().max()) < 1e-5


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


@pytest.mark.parametrize("fmt", ["multidex", "dexgraspanything"])
def test_pickled_code_in_pt_is_refused(tmp_path, fmt):
    marker = tmp_path / "pwned"
    torch.save({"info": _Evil(marker), "metadata": []}, tmp_path / "evil.pt")
    with pytest.raises(InvalidInputError, match="weights_only=True"):
        import_grasps(fmt, tmp_path / "evil.pt")
    assert not marker.exists()


@pytest.mark.parametrize("content", ["garbage", "no-metadata", "short-q", "bad-entry"])
def test_corrupt_pt_files(tmp_path, content, poses):
    path = tmp_path / "bad.pt"
    if content == "garbage":
        path.write_bytes(b"PK\x03\x04 certainly not a torch file")
    elif content == "no-metadata":
        torch.save({"info": {}}, path)
    elif content == "short-q":
        torch.save({"info": {}, "metadata": [(torch.zeros(30), "o")]}, path)
    else:
        torch.save({"info": {}, "metadata": [("o",)]}, path)
    with pytest.raises(InvalidInputError):
        import_grasps("multidex", path)


def test_dexgraspanything_entry_missing_key(tmp_path):
    torch.save({"info": {}, "metadata": [{"rotations": torch.eye(3), "object_name": "o"}]}, tmp_path / "x.pt")
    with pytest.raises(InvalidInputError, match="joint_positions"):
        import_grasps("dexgraspanything", tmp_path / "x.pt")


@pytest.mark.parametrize("d6, where", [(torch.zeros(6), "all zero"), (torch.tensor([1.0, 2, 3, 2, 4, 6]), "parallel"),
                                      (torch.tensor([0.0, 0, 0, 0, 1, 0]), "first column zero")])
def test_a_6d_rotation_that_names_no_rotation_is_refused(tmp_path, poses, capsys, d6, where):
    """Issue 23: an all-zero 6-D rotation was written as R = 0 with exit 0."""
    from equigrasp.cli import main

    Rs, ts = poses
    good = pose_vector(Rs[0], ts[0], urdf_joints())
    bad = good.clone()
    bad[3:9] = d6
    torch.save({"info": {}, "metadata": [(good, "sem-Mug"), (bad, "sem-Mug")]}, tmp_path / "shadowhand.pt")
    with pytest.raises(InvalidInputError, match=r"metadata\[1\]: the 6D rotation .* names no rotation"):
        import_grasps("multidex", tmp_path / "shadowhand.pt")
    assert main(["import", "multidex", str(tmp_path / "shadowhand.pt"), "--out", str(tmp_path / "out")]) == 2
    assert "names no rotation" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_import_writes_no_file_its_reader_would_refuse(tmp_path, poses, capsys):
    """A source rotation that is not one (here DexGraspAnything's R = 0) stops the import before any file."""
    from equigrasp.cli import main

    Rs, ts = poses
    meta = [{"rotations": torch.as_tensor(R).float(), "translations": torch.as_tensor(b).float(),
             "joint_positions": urdf_joints().float(), "object_name": name}
            for R, b, name in zip(Rs, ts, ["a", "b", "c", "d"])]
    meta[2]["rotations"] = torch.zeros(3, 3)
    torch.save({"info": {}, "metadata": meta}, tmp_path / "x.pt")
    assert main(["import", "dexgraspanything", str(tmp_path / "x.pt"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "object 'c'" in err and "rotation of grasp 0 is not a rotation matrix" in err, err
    assert not (tmp_path / "out").exists()

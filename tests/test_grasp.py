"""Grasp container, transforms, vector form and the HDF5 file format."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from equigrasp.errors import InvalidInputError
from equigrasp.grasp import FORMAT_VERSION, Grasp
from equigrasp.hands import get_hand


def random_rotations(n: int, seed: int) -> torch.Tensor:
    return torch.from_numpy(Rotation.random(n, random_state=seed).as_matrix()).float()


def make_grasps(b: int = 5, seed: int = 0, **optional) -> Grasp:
    hand = get_hand("shadow")
    g = torch.Generator().manual_seed(seed)
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    joints = lo + (hi - lo) * torch.rand(b, hand.dof, generator=g)
    return Grasp("shadow", random_rotations(b, seed), 0.1 * torch.randn(b, 3, generator=g), joints,
                 tuple(hand.joint_names), object_id="primitives/sphere_r040", **optional)


def with_contacts(b: int = 5, c: int = 4) -> Grasp:
    g = torch.Generator().manual_seed(1)
    normals = torch.nn.functional.normalize(torch.randn(b, c, 3, generator=g), dim=-1)
    return make_grasps(b, contacts=torch.randn(b, c, 3, generator=g), normals=normals,
                       forces=torch.randn(b, c, 3, generator=g), scores=torch.rand(b, generator=g))


def assert_same(a: Grasp, b: Grasp, atol: float = 1e-6) -> None:
    assert (a.hand, a.joint_names, a.object_id) == (b.hand, b.joint_names, b.object_id)
    for name in ("rotation", "translation", "joints", "pregrasp_joints", "squeeze_joints",
                 "pregrasp_rotation", "pregrasp_translation", "contacts", "normals", "forces", "scores"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            torch.testing.assert_close(x, y, atol=atol, rtol=0)


def test_indexing_and_concatenation():
    grasps = with_contacts(6)
    assert len(grasps) == 6
    assert len(grasps[2]) == 1 and len(grasps[-1]) == 1
    torch.testing.assert_close(grasps[-1].joints, grasps.joints[-1:])
    torch.testing.assert_close(grasps[1:4].contacts, grasps.contacts[1:4])
    picked = grasps[torch.tensor([5, 0])]
    torch.testing.assert_close(picked.translation, grasps.translation[[5, 0]])
    both = Grasp.cat([grasps[:2], grasps[2:]])
    assert_same(both, grasps)
    # an optional field missing from one part is dropped, not invented
    mixed = Grasp.cat([grasps[:2], make_grasps(3)])
    assert mixed.contacts is None and len(mixed) == 5


def test_shape_errors_name_the_field():
    grasps = make_grasps(3)
    with pytest.raises(InvalidInputError, match="joints has shape"):
        Grasp("shadow", grasps.rotation, grasps.translation, grasps.joints[:, :5], grasps.joint_names)
    with pytest.raises(InvalidInputError, match="translation has shape"):
        Grasp("shadow", grasps.rotation, grasps.translation[:2], grasps.joints, grasps.joint_names)


def test_se3_transform_moves_hand_with_object():
    grasps = with_contacts(4)
    rot, t = random_rotations(1, 7)[0], torch.tensor([0.3, -0.2, 0.1])
    moved = grasps.transform(rot, t)
    # The pose of the hand relative to the object is unchanged: T' = T_move T
    torch.testing.assert_close(moved.rotation, rot @ grasps.rotation)
    torch.testing.assert_close(moved.translation, grasps.translation @ rot.T + t)
    torch.testing.assert_close(moved.normals.norm(dim=-1), grasps.normals.norm(dim=-1))
    torch.testing.assert_close(moved.joints, grasps.joints)
    # contacts keep their distance to the hand root
    d0 = (grasps.contacts - grasps.translation[:, None]).norm(dim=-1)
    d1 = (moved.contacts - moved.translation[:, None]).norm(dim=-1)
    torch.testing.assert_close(d0, d1, atol=1e-5, rtol=0)
    # and the inverse brings everything back
    back = moved.transform(rot.T, -t @ rot)
    assert_same(back, grasps, atol=1e-5)


def test_sim3_scale_moves_translation_not_joints_or_rotation():
    grasps = with_contacts(3)
    scaled = grasps.transform(torch.eye(3), torch.zeros(3), scale=2.0)
    torch.testing.assert_close(scaled.translation, 2 * grasps.translation)
    torch.testing.assert_close(scaled.contacts, 2 * grasps.contacts)
    torch.testing.assert_close(scaled.rotation, grasps.rotation)
    torch.testing.assert_close(scaled.joints, grasps.joints)
    torch.testing.assert_close(scaled.forces, grasps.forces)
    with pytest.raises(InvalidInputError, match="scale must be positive"):
        grasps.transform(torch.eye(3), torch.zeros(3), scale=0.0)
    with pytest.raises(InvalidInputError, match="proper rotation"):
        grasps.transform(torch.diag(torch.tensor([1.0, 1.0, -1.0])), torch.zeros(3))
    with pytest.raises(InvalidInputError, match="proper rotation"):
        grasps.transform(2 * torch.eye(3), torch.zeros(3))


def test_pregrasp_root_pose_moves_saves_and_is_checked(tmp_path):
    base = make_grasps(4)
    grasps = make_grasps(4, pregrasp_rotation=random_rotations(4, 3), pregrasp_translation=base.translation + 0.01)
    rot, t = random_rotations(1, 8)[0], torch.tensor([0.1, 0.2, -0.3])
    moved = grasps.transform(rot, t, scale=1.5)
    torch.testing.assert_close(moved.pregrasp_rotation, rot @ grasps.pregrasp_rotation)
    torch.testing.assert_close(moved.pregrasp_translation, 1.5 * grasps.pregrasp_translation @ rot.T + t)
    assert_same(Grasp.load(grasps.save(tmp_path / "g.h5")), grasps)
    assert_same(grasps[1:3], make_grasps(4, pregrasp_rotation=grasps.pregrasp_rotation,
                                         pregrasp_translation=grasps.pregrasp_translation)[1:3])
    with pytest.raises(InvalidInputError, match="give both or neither"):
        make_grasps(4, pregrasp_rotation=grasps.pregrasp_rotation)
    with pytest.raises(InvalidInputError, match="pregrasp_rotation of grasp 2 is not a rotation"):
        bad = grasps.pregrasp_rotation.clone()
        bad[2] *= 2
        make_grasps(4, pregrasp_rotation=bad, pregrasp_translation=grasps.pregrasp_translation).validate()


def test_vector_round_trip():
    grasps = make_grasps(8)
    vector = grasps.to_vector()
    assert vector.shape == (8, 9 + 24)
    back = Grasp.from_vector("shadow", grasps.joint_names, vector, object_id=grasps.object_id)
    assert_same(back, grasps, atol=1e-5)
    # the 6D part is the first two columns of R
    torch.testing.assert_close(vector[:, 3:6], grasps.rotation[:, :, 0])
    torch.testing.assert_close(vector[:, 6:9], grasps.rotation[:, :, 1])
    with pytest.raises(InvalidInputError, match=r"must be \(B, 33\)"):
        Grasp.from_vector("shadow", grasps.joint_names, vector[:, :-1])


def test_file_round_trip(tmp_path):
    grasps = with_contacts(5)
    grasps = Grasp(**{**grasps.__dict__, "pregrasp_joints": 0.9 * grasps.joints,
                      "squeeze_joints": 1.1 * grasps.joints})
    path = grasps.save(tmp_path / "sub" / "g.h5")
    assert not list(path.parent.glob(".*tmp")), "temporary file left behind"
    loaded = Grasp.load(path)
    assert_same(loaded, grasps)
    with h5py.File(path) as f:  # readable without equigrasp, as docs/grasp-format.md says
        assert f.attrs["format_version"] == FORMAT_VERSION
        assert f.attrs["units"] == "m,rad"
        assert f["joints"].dtype == np.float32 and f["rotation"].shape == (5, 3, 3)
        assert list(f.attrs["joint_names"])[0] in {b"robot0:WRJ1", "robot0:WRJ1"}


def test_load_reorders_joints_written_in_another_order(tmp_path):
    grasps = make_grasps(3)
    perm = torch.randperm(24, generator=torch.Generator().manual_seed(0))
    shuffled = Grasp("shadow", grasps.rotation, grasps.translation, grasps.joints[:, perm],
                     tuple(grasps.joint_names[i] for i in perm))
    loaded = Grasp.load(shuffled.save(tmp_path / "g.h5"))
    assert loaded.joint_names == grasps.joint_names
    torch.testing.assert_close(loaded.joints, grasps.joints)


def _write(path, **overrides):
    grasps = make_grasps(2)
    data = {"rotation": grasps.rotation.numpy(), "translation": grasps.translation.numpy(),
            "joints": grasps.joints.numpy()}
    attrs = {"format_version": 1, "hand": "shadow", "units": "m,rad",
             "joint_names": np.array(grasps.joint_names, dtype=h5py.string_dtype())}
    for key, value in overrides.items():
        (data if key in data else attrs)[key] = value
    with h5py.File(path, "w") as f:
        f.attrs.update({k: v for k, v in attrs.items() if v is not None})
        for k, v in data.items():
            if v is not None:
                f.create_dataset(k, data=v)
    return path


@pytest.mark.parametrize("overrides, message", [
    ({"units": "mm,deg"}, "units are 'mm,deg'"),
    ({"format_version": 99}, "newer than this equigrasp reads"),
    ({"format_version": 0}, "format_version must be a positive integer"),
    ({"format_version": np.array([1, 2])}, "format_version must be a positive integer"),
    ({"format_version": "1"}, "format_version must be a positive integer"),
    ({"joints": None}, "missing dataset 'joints'"),
    ({"hand": None}, "missing attribute 'hand'"),
    ({"joints": np.full((2, 24), np.nan, np.float32)}, "joints of grasp 0 is not finite"),
    ({"rotation": np.tile(2 * np.eye(3, dtype=np.float32), (2, 1, 1))}, "not a rotation matrix"),
    ({"rotation": np.tile(np.diag([1, 1, -1]).astype(np.float32), (2, 1, 1))}, "det = -1"),
    ({"joints": np.full((2, 24), 3.0, np.float32)}, "outside its limits"),
    ({"joints": np.zeros((2, 20), np.float32)}, "joints has shape"),
    ({"joint_names": np.array(["a"] * 24, dtype=h5py.string_dtype())}, "joint_names do not match"),
    ({"hand": "robotiq"}, "shadow"),  # unknown hand: the error lists the registered ones
])
def test_load_rejects_bad_files_with_a_clear_error(tmp_path, overrides, message):
    path = _write(tmp_path / "bad.h5", **overrides)
    with pytest.raises(Exception, match=message) as info:
        Grasp.load(path)
    from equigrasp.errors import EquigraspError
    assert isinstance(info.value, EquigraspError)


def test_load_rejects_missing_and_corrupt_files(tmp_path):
    with pytest.raises(InvalidInputError, match="does not exist"):
        Grasp.load(tmp_path / "nope.h5")
    corrupt = tmp_path / "corrupt.h5"
    corrupt.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(InvalidInputError, match="not a readable HDF5"):
        Grasp.load(corrupt)

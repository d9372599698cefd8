"""What ``equigrasp sample`` accepts: ids, meshes, clouds, depth images; and what it refuses."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.objects import load_object
from equigrasp.objects.camera import DepthCamera, render_depth
from equigrasp.objects.inputs import load_input, read_pcd

SPHERE = "primitives/sphere_r040"


def gen(seed=0):
    return torch.Generator().manual_seed(seed)


def sphere_points(n=3000, radius=0.04, seed=0):
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return radius * normals, normals


def check_cloud(given, n, radius=0.04):
    cloud = given.cloud
    assert cloud.shape == (n, 6) and cloud.dtype == torch.float32
    torch.testing.assert_close(cloud[:, 3:].norm(dim=1), torch.ones(n), atol=1e-4, rtol=0)
    np.testing.assert_allclose(cloud[:, :3].norm(dim=1).numpy(), radius, atol=2e-3)


def test_builtin_ids_and_close_names():
    given = load_input(SPHERE, points=500, generator=gen())
    assert given.kind == "object" and given.name == SPHERE and given.object is not None
    check_cloud(given, 500)
    with pytest.raises(UnknownNameError, match="did you mean primitives/cylinder_r030_h120"):
        load_input("primitives/cylinder_r030", points=500, generator=gen())


def test_mesh_units_are_read_or_refused(tmp_path):
    mesh = load_object(SPHERE).mesh.copy()
    mesh.apply_scale(1000.0)  # written in millimetres
    mesh.export(tmp_path / "ball_mm.stl")
    given = load_input(tmp_path / "ball_mm.stl", points=400, generator=gen())
    assert given.kind == "mesh" and any("millimetres" in note for note in given.notes)
    np.testing.assert_allclose(given.object.extents, load_object(SPHERE).extents, rtol=1e-6)
    check_cloud(given, 400)
    with pytest.raises(InvalidInputError, match="looks like millimetres; pass --units mm"):
        load_input(tmp_path / "ball_mm.stl", points=400, generator=gen(), units="m")
    assert load_input(tmp_path / "ball_mm.stl", points=400, generator=gen(), units="mm").notes == ()
    trimesh.creation.icosphere(radius=0.001).export(tmp_path / "tiny.obj")
    with pytest.raises(InvalidInputError, match="too small"):
        load_input(tmp_path / "tiny.obj", points=400, generator=gen(), units="m")


def test_clouds_in_every_format_with_and_without_normals(tmp_path):
    xyz, normals = sphere_points()
    np.save(tmp_path / "c3.npy", xyz)
    np.save(tmp_path / "c6.npy", np.concatenate([xyz, normals], 1))
    np.savez(tmp_path / "c.npz", points=xyz, normals=normals)
    trimesh.PointCloud(xyz).export(tmp_path / "c.ply")
    with open(tmp_path / "n.ply", "w") as f:  # ASCII, with normals
        f.write(f"ply\nformat ascii 1.0\nelement vertex {len(xyz)}\nproperty float x\nproperty float y\n"
                "property float z\nproperty float nx\nproperty float ny\nproperty float nz\nend_header\n")
        f.write("\n".join(" ".join(f"{v:.6f}" for v in row) for row in np.concatenate([xyz, normals], 1)) + "\n")
    for name in ("c3.npy", "c6.npy", "c.npz", "c.ply", "n.ply"):
        given = load_input(tmp_path / name, points=1000, generator=gen())
        assert given.kind == "cloud" and given.object is None and given.name == f"file/{name.split('.')[0]}", name
        check_cloud(given, 1000)
        outward = (given.cloud[:, :3] * given.cloud[:, 3:]).sum(1) / 0.04
        assert float(outward.min()) > 0.9, f"{name}: normals do not point outward"
        assert any("estimated" in n for n in given.notes) == (name in ("c3.npy", "c.ply"))


def _write_pcd(path, xyz, normals, binary):
    fields = "x y z normal_x normal_y normal_z"
    header = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE 4 4 4 4 4 4\nTYPE F F F F F F\nCOUNT 1 1 1 1 1 1\n"
              f"WIDTH {len(xyz)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(xyz)}\n"
              f"DATA {'binary' if binary else 'ascii'}\n")
    table = np.concatenate([xyz, normals], 1).astype("<f4")
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if binary:
            f.write(table.tobytes())
        else:
            f.write("\n".join(" ".join(f"{v:.7g}" for v in row) for row in table).encode("ascii"))


@pytest.mark.parametrize("binary", [False, True])
def test_pcd_files_are_read_exactly(tmp_path, binary):
    xyz, normals = sphere_points(200)
    _write_pcd(tmp_path / "c.pcd", xyz, normals, binary)
    points, read_normals = read_pcd(tmp_path / "c.pcd")
    np.testing.assert_allclose(points, xyz, atol=1e-6)
    np.testing.assert_allclose(read_normals, normals, atol=1e-6)


def test_pcd_padding_and_multi_count_fields(tmp_path):
    xyz, _ = sphere_points(50)
    header = ("VERSION 0.7\nFIELDS x y z _ rgb _ hist\nSIZE 4 4 4 1 4 1 4\nTYPE F F F U F U F\n"
              "COUNT 1 1 1 4 1 4 3\nWIDTH 50\nHEIGHT 1\nPOINTS 50\nDATA binary\n")
    row = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("p", "u1", 4), ("rgb", "<f4"), ("q", "u1", 4),
                    ("hist", "<f4", 3)])
    data = np.zeros(50, row)
    data["x"], data["y"], data["z"] = xyz.T
    data["hist"] = 7.0
    (tmp_path / "p.pcd").write_bytes(header.encode() + data.tobytes())
    points, normals = read_pcd(tmp_path / "p.pcd")
    np.testing.assert_allclose(points, xyz, atol=1e-6)
    assert normals is None


def test_depth_images_with_intrinsics_and_a_mask(tmp_path):
    obj = load_object(SPHERE)
    # fx != fy and an off-centre principal point: a swapped or flipped axis would move the sphere
    camera = DepthCamera(150.0, 120.0, 70.0, 50.0, 160, 120, DepthCamera.look_at(np.array([0.0, -0.3, 0.0])).T_world_camera)
    T_world_object = np.eye(4)
    T_world_object[:3, 3] = camera.T_world_camera[:3, :3] @ np.array([0.03, -0.02, 0.0])  # camera x right, y down
    depth = render_depth(obj, camera, T_world_object=T_world_object).numpy()
    Image.fromarray(np.round(depth * 1000).astype(np.uint16)).save(tmp_path / "depth.png")
    intrinsics = {"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy}
    (tmp_path / "camera.json").write_text(json.dumps(intrinsics))
    given = load_input(tmp_path / "depth.png", points=500, generator=gen(), intrinsics=tmp_path / "camera.json")
    assert given.kind == "depth" and given.object is None
    # camera frame: the sphere's centre is 0.3 m down the optical axis, 3 cm right and 2 cm up
    centre = np.array([0.03, -0.02, 0.3])
    distance = np.linalg.norm(given.cloud[:, :3].numpy() - centre, axis=1)
    np.testing.assert_allclose(distance, 0.04, atol=1.5e-3)  # 1 mm depth quantisation
    toward_camera = (given.cloud[:, 3:].numpy() * -given.cloud[:, :3].numpy()).sum(1)
    assert (toward_camera > 0).all()
    left = int(round(camera.cx + camera.fx * 0.03 / 0.3))  # the image column of the sphere's centre
    mask = np.zeros(depth.shape + (3,), np.uint8)
    mask[:, :left, 1] = 255  # the left half of the sphere, marked in green only
    Image.fromarray(mask).save(tmp_path / "mask.png")
    half = load_input(tmp_path / "depth.png", points=200, generator=gen(), intrinsics=tmp_path / "camera.json",
                      mask=tmp_path / "mask.png")
    assert float(half.cloud[:, 0].max()) < 0.032 and float(half.cloud[:, 0].min()) < 0.0
    np.save(tmp_path / "flat_mask.npy", np.ones(10))
    with pytest.raises(InvalidInputError, match="must be an"):
        load_input(tmp_path / "depth.png", points=200, generator=gen(), intrinsics=tmp_path / "camera.json",
                   mask=tmp_path / "flat_mask.npy")
    with pytest.raises(InvalidInputError, match="does not apply to depth"):
        load_input(tmp_path / "depth.png", points=200, generator=gen(), intrinsics=tmp_path / "camera.json", units="cm")
    (tmp_path / "bad.json").write_text(json.dumps(intrinsics | {"depth_scale": "mm"}))
    with pytest.raises(InvalidInputError, match="depth_scale must be a positive number"):
        load_input(tmp_path / "depth.png", points=200, generator=gen(), intrinsics=tmp_path / "bad.json")
    (tmp_path / "bad.json").write_text(json.dumps(intrinsics | {"fx": "150"}))
    with pytest.raises(InvalidInputError, match="fx must be a number"):
        load_input(tmp_path / "depth.png", points=200, generator=gen(), intrinsics=tmp_path / "bad.json")
    Image.fromarray(mask[:60]).save(tmp_path / "small_mask.png")
    with pytest.raises(InvalidInputError, match="must match"):
        load_input(tmp_path / "depth.png", points=200, generator=gen(), intrinsics=tmp_path / "camera.json",
                   mask=tmp_path / "small_mask.png")
    with pytest.raises(InvalidInputError, match="--intrinsics"):
        load_input(tmp_path / "depth.png", points=200, generator=gen())


def test_bad_clouds_are_refused_with_the_fix(tmp_path):
    xyz, _ = sphere_points()
    broken = xyz.copy()
    broken[5] = np.nan
    cases = {
        "nan.npy": (broken, "1 of 3000 points with NaN"),
        "empty.npy": (np.zeros((0, 3)), "no points"),
        "sparse.npy": (xyz[:20], "too sparse"),
        "flat.npy": (xyz[:, :2], r"shape \(3000, 2\)"),
    }
    np.savez(tmp_path / "badnormals.npz", points=xyz, normals=xyz[:, :2])
    with pytest.raises(InvalidInputError, match=r"normals have shape \(3000, 2\)"):
        load_input(tmp_path / "badnormals.npz", points=500, generator=gen())
    for name, (array, message) in cases.items():
        np.save(tmp_path / name, array)
        with pytest.raises(InvalidInputError, match=message):
            load_input(tmp_path / name, points=500, generator=gen())
    (tmp_path / "corrupt.npz").write_bytes(b"not a zip file")
    with pytest.raises(InvalidInputError, match="corrupt"):
        load_input(tmp_path / "corrupt.npz", points=500, generator=gen())
    with pytest.raises(InvalidInputError, match="does not exist"):
        load_input(tmp_path / "missing.ply", points=500, generator=gen())
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(InvalidInputError, match="unsupported file type"):
        load_input(tmp_path / "notes.txt", points=500, generator=gen())


def test_estimated_normals_of_a_cloud_follow_a_concave_surface(tmp_path):
    # A banana's inner curve: "away from the centroid" gets it wrong, the surface-consistent estimate
    # does not (a depth image's normals face the camera: test_depth_images_with_intrinsics_and_a_mask).
    mesh = load_object("household/banana").mesh
    xyz, faces = trimesh.sample.sample_surface(mesh, 1024, seed=0)
    truth = mesh.face_normals[faces]
    np.save(tmp_path / "banana.npy", xyz)
    given = load_input(tmp_path / "banana.npy", points=1024, generator=gen(), units="m")
    order = np.lexsort(xyz.T[::-1])  # the cloud is shuffled: match points by position
    got = given.cloud.double().numpy()
    mine = got[np.lexsort(got[:, :3].T[::-1])]
    agree = (mine[:, 3:] * truth[order]).sum(1)
    assert np.abs(mine[:, :3] - xyz[order]).max() < 1e-6
    naive = ((xyz - xyz.mean(0)) * truth).sum(1) > 0  # what the centroid rule would have made right
    assert float(np.mean(agree > 0)) > 0.97 and float(np.mean(naive)) < 0.9, (np.mean(agree > 0), np.mean(naive))

"""ObjectModel: file reading, repair, each validation error, properties, surface sampling."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
import trimesh

from equigrasp.errors import InvalidInputError
from equigrasp.objects import ObjectModel


def _box(extents=(0.08, 0.05, 0.03)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents)


def _sphere_with_hole(n_faces_removed: str) -> trimesh.Trimesh:
    """Icosphere (r = 5 cm) with one face removed ("one") or a vertex's whole fan removed ("fan")."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    mask = np.ones(len(sphere.faces), dtype=bool)
    if n_faces_removed == "one":
        mask[10] = False
    else:
        fan = sphere.vertex_faces[7]
        mask[fan[fan >= 0]] = False
    sphere.update_faces(mask)
    return sphere


# ---------------------------------------------------------------- files and units


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".glb"])
def test_from_file_reads_each_format_in_metres(tmp_path, suffix):
    path = tmp_path / f"box{suffix}"
    _box().export(path)
    obj = ObjectModel.from_file(path)
    assert obj.name == "file/box"
    np.testing.assert_allclose(obj.extents, [0.08, 0.05, 0.03], atol=1e-7)  # STL/GLB store float32
    assert obj.volume == pytest.approx(0.08 * 0.05 * 0.03, rel=1e-6)


@pytest.mark.parametrize("units,factor", [("mm", 1000.0), ("cm", 100.0)])
def test_from_file_converts_units(tmp_path, units, factor):
    path = tmp_path / "box.stl"
    _box().apply_scale(factor).export(path)
    obj = ObjectModel.from_file(path, units=units, name="mine/box")
    assert obj.name == "mine/box"
    np.testing.assert_allclose(obj.extents, [0.08, 0.05, 0.03], atol=1e-7)


def test_millimetre_file_read_as_metres_suggests_units_mm(tmp_path):
    path = tmp_path / "part.stl"
    _box().apply_scale(1000.0).export(path)  # 80 mm long, written in mm
    with pytest.raises(InvalidInputError) as info:
        ObjectModel.from_file(path)
    message = str(info.value)
    assert "larger than 2 m" in message and 'units="mm"' in message and "--units mm" in message


def test_tiny_object_is_rejected_with_size_message():
    with pytest.raises(InvalidInputError, match="smaller than 1 cm"):
        ObjectModel.from_trimesh(_box((0.005, 0.004, 0.003)), "tiny")


def test_huge_in_memory_mesh_suggests_apply_scale():
    with pytest.raises(InvalidInputError, match=r"apply_scale\(0.001\)"):
        ObjectModel.from_trimesh(_box((80.0, 50.0, 30.0)), "huge")


def test_unknown_units_lists_choices(tmp_path):
    path = tmp_path / "box.stl"
    _box().export(path)
    with pytest.raises(InvalidInputError, match="units='inch'.*'cm', 'm', 'mm'"):
        ObjectModel.from_file(path, units="inch")


def test_corrupt_file_error_names_the_file(tmp_path):
    path = tmp_path / "broken.glb"
    path.write_bytes(b"glTF\x02\x00\x00\x00 this is not a real binary gltf")
    with pytest.raises(InvalidInputError, match="broken.glb"):
        ObjectModel.from_file(path)


def test_garbage_stl_error_names_the_file(tmp_path):
    path = tmp_path / "noise.stl"
    path.write_bytes(bytes(range(256)) * 3)
    with pytest.raises(InvalidInputError, match="noise.stl"):
        ObjectModel.from_file(path)


def test_missing_and_unsupported_files(tmp_path):
    with pytest.raises(InvalidInputError, match="does not exist"):
        ObjectModel.from_file(tmp_path / "absent.obj")
    other = tmp_path / "model.fbx"
    other.write_text("x")
    with pytest.raises(InvalidInputError, match="supported: .obj"):
        ObjectModel.from_file(other)


# ---------------------------------------------------------------- validation errors


def test_empty_mesh():
    with pytest.raises(InvalidInputError, match="is empty"):
        ObjectModel.from_trimesh(trimesh.Trimesh(), "empty")


def test_nan_and_inf_vertices():
    mesh = _box()
    vertices = np.array(mesh.vertices)
    vertices[3] = [np.nan, 0.0, 0.0]
    vertices[5] = [np.inf, 0.0, 0.0]
    bad = trimesh.Trimesh(vertices=vertices, faces=mesh.faces, process=False)
    with pytest.raises(InvalidInputError, match="2 vertices with NaN or infinite"):
        ObjectModel.from_trimesh(bad, "nan")


def test_degenerate_meshes():
    collinear = trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0], [0.1, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(InvalidInputError, match="degenerate: all 1 faces have zero area"):
        ObjectModel.from_trimesh(collinear, "collinear")
    square = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]])
    with pytest.raises(InvalidInputError, match="degenerate: it is flat"):
        ObjectModel.from_trimesh(square, "square")
    flap = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 1]], process=False)
    with pytest.raises(InvalidInputError, match="cancel in back-to-back pairs"):
        ObjectModel.from_trimesh(flap, "flap")


def test_large_hole_is_reported_and_close_holes_fixes_it():
    with pytest.raises(InvalidInputError) as info:
        ObjectModel.from_trimesh(_sphere_with_hole("fan"), "holey")
    message = str(info.value)
    assert "not watertight" in message and "boundary edges" in message and "close_holes=True" in message
    closed = ObjectModel.from_trimesh(_sphere_with_hole("fan"), "holey", close_holes=True)
    assert closed.volume == pytest.approx(4 / 3 * np.pi * 0.05**3, rel=0.02)


def test_repair_fills_triangle_hole_merges_vertices_and_fixes_winding():
    assert ObjectModel.from_trimesh(_sphere_with_hole("one"), "one").mesh.is_watertight
    soup = _box()
    unmerged = trimesh.Trimesh(vertices=soup.triangles.reshape(-1, 3), faces=np.arange(36).reshape(12, 3), process=False)
    assert not unmerged.is_watertight
    assert ObjectModel.from_trimesh(unmerged, "soup").volume == pytest.approx(0.08 * 0.05 * 0.03, rel=1e-9)
    inverted = _box()
    inverted.invert()
    assert ObjectModel.from_trimesh(inverted, "inverted").volume > 0


def test_constructor_does_not_repair():
    with pytest.raises(InvalidInputError, match="not watertight"):
        ObjectModel("raw", _sphere_with_hole("one"))
    with pytest.raises(InvalidInputError, match="non-empty string"):
        ObjectModel("", _box())


# ---------------------------------------------------------------- properties and frames


def test_properties_in_mesh_frame_without_recentring():
    mesh = _box((0.1, 0.06, 0.04))
    mesh.apply_translation([0.2, -0.1, 0.05])
    obj = ObjectModel.from_trimesh(mesh, "offset/box")
    np.testing.assert_allclose(obj.centroid, [0.2, -0.1, 0.05], atol=1e-12)
    np.testing.assert_allclose(obj.extents, [0.1, 0.06, 0.04], atol=1e-12)
    assert obj.size == pytest.approx(0.1)
    assert obj.volume == pytest.approx(0.1 * 0.06 * 0.04)
    centred = obj.centred()
    assert centred.name == "offset/box:centred"
    np.testing.assert_allclose(centred.centroid, 0.0, atol=1e-12)
    np.testing.assert_allclose(obj.centroid, [0.2, -0.1, 0.05], atol=1e-12)  # original untouched


def test_input_mesh_is_copied():
    mesh = _box()
    obj = ObjectModel.from_trimesh(mesh, "copy")
    mesh.apply_scale(2.0)
    np.testing.assert_allclose(obj.extents, [0.08, 0.05, 0.03])


def test_pickle_round_trip_keeps_queries():
    obj = ObjectModel.from_trimesh(_box(), "pickled")
    query = torch.tensor([[0.0, 0.0, 0.1]])
    before = obj.signed_distance(query)
    restored = pickle.loads(pickle.dumps(obj))
    torch.testing.assert_close(restored.signed_distance(query), before)


# ---------------------------------------------------------------- surface sampling


def test_sampling_is_deterministic_under_a_generator():
    obj = ObjectModel.from_trimesh(trimesh.creation.icosphere(3, 0.04), "ball")
    a = obj.sample_surface(500, generator=torch.Generator().manual_seed(7))
    b = obj.sample_surface(500, generator=torch.Generator().manual_seed(7))
    c = obj.sample_surface(500, generator=torch.Generator().manual_seed(8))
    torch.testing.assert_close(a[0], b[0], rtol=0, atol=0)
    torch.testing.assert_close(a[1], b[1], rtol=0, atol=0)
    assert not torch.equal(a[0], c[0])
    assert a[0].shape == (500, 3) and a[0].dtype == torch.float32
    with pytest.raises(TypeError):
        obj.sample_surface(10)  # generator is a required keyword
    with pytest.raises(InvalidInputError, match="generator"):
        obj.sample_surface(10, generator=None)


def test_samples_lie_on_surface_with_outward_unit_normals():
    obj = ObjectModel.from_trimesh(_box((0.1, 0.06, 0.04)), "box")
    points, normals = obj.sample_surface(2000, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert obj.signed_distance(points).abs().max() < 1e-12
    torch.testing.assert_close(normals.norm(dim=1), torch.ones(2000, dtype=torch.float64))
    # on a box the outward normal is the axis of the coordinate at its bound
    axis = normals.abs().argmax(dim=1)
    half = torch.tensor([0.05, 0.03, 0.02], dtype=torch.float64)
    coordinate = points.gather(1, axis[:, None]).squeeze(1)
    torch.testing.assert_close(coordinate, half[axis] * normals.gather(1, axis[:, None]).squeeze(1))


def test_sampling_is_area_weighted():
    extents = np.array([0.1, 0.06, 0.04])
    obj = ObjectModel.from_trimesh(_box(tuple(extents)), "box")
    n = 20000
    _, normals = obj.sample_surface(n, generator=torch.Generator().manual_seed(1))
    counts = np.bincount(normals.abs().argmax(dim=1).numpy(), minlength=3)
    areas = np.array([extents[1] * extents[2], extents[0] * extents[2], extents[0] * extents[1]])
    expected = n * areas / areas.sum()
    # binomial standard deviation is below 70 here; allow 5 sigma
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected)), (counts, expected)


def test_sampling_rejects_bad_n():
    obj = ObjectModel.from_trimesh(_box(), "box")
    with pytest.raises(InvalidInputError, match="positive integer"):
        obj.sample_surface(0, generator=torch.Generator())

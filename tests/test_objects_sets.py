"""Built-in object sets: stable ids and sizes, loading, missing extras, unknown names."""

from __future__ import annotations

import importlib.metadata
import time

import numpy as np
import pytest
import trimesh

from equigrasp.errors import InvalidInputError, MissingExtraError, UnknownNameError
from equigrasp.objects import (
    load_object,
    object_extents,
    object_set,
    object_set_names,
    object_sizes,
    scaled_object_id,
    split_scale,
)
from equigrasp.objects import shapes as shapes_module
from equigrasp.objects.primitives import primitive_dimensions, primitive_extents
from extras import needs_household, needs_shapes


PRIMITIVE_IDS = [
    "primitives/box_x040_y040_z040", "primitives/box_x060_y060_z060", "primitives/box_x080_y080_z080",
    "primitives/box_x050_y030_z120", "primitives/box_x100_y060_z025", "primitives/box_x150_y040_z040",
    "primitives/box_x200_y050_z020", "primitives/cylinder_r020_h040", "primitives/cylinder_r020_h100",
    "primitives/cylinder_r030_h120", "primitives/cylinder_r040_h060", "primitives/cylinder_r015_h180",
    "primitives/cylinder_r050_h030", "primitives/sphere_r020", "primitives/sphere_r030",
    "primitives/sphere_r040", "primitives/sphere_r055", "primitives/capsule_r015_h080",
    "primitives/capsule_r020_h120", "primitives/capsule_r030_h160", "primitives/torus_r030_t012",
    "primitives/torus_r040_t010", "primitives/torus_r050_t015", "primitives/ellipsoid_a050_b030_c020",
    "primitives/ellipsoid_a040_b040_c025", "primitives/ellipsoid_a070_b035_c035",
]  # fmt: skip


def test_set_names_and_default():
    assert object_set_names() == ["primitives", "household", "shapes"]
    assert object_set() == PRIMITIVE_IDS


def test_primitive_ids_encode_dimensions():
    for object_id, extents in object_sizes("primitives"):
        key = object_id.split("/")[1]
        np.testing.assert_allclose(extents, primitive_extents(key), atol=1e-4)
        assert 0.04 <= extents.max() <= 0.20, object_id
    assert primitive_dimensions("cylinder_r030_h120") == ("cylinder", {"r": 0.03, "h": 0.12})


@pytest.mark.parametrize("object_id", PRIMITIVE_IDS)
def test_every_primitive_loads_closed_and_convex_unless_torus(object_id):
    obj = load_object(object_id)
    assert obj.name == object_id
    assert obj.mesh.is_watertight and obj.volume > 0
    assert obj.mesh.is_convex == ("torus" not in object_id)
    np.testing.assert_allclose(obj.centroid, 0.0, atol=1e-9)


def test_primitive_volumes_match_formulas():
    assert load_object("primitives/box_x050_y030_z120").volume == pytest.approx(0.05 * 0.03 * 0.12)
    assert load_object("primitives/sphere_r030").volume == pytest.approx(4 / 3 * np.pi * 0.03**3, rel=3e-3)
    assert load_object("primitives/cylinder_r030_h120").volume == pytest.approx(np.pi * 0.03**2 * 0.12, rel=2e-3)
    torus = 2 * np.pi**2 * 0.04 * 0.01**2
    assert load_object("primitives/torus_r040_t010").volume == pytest.approx(torus, rel=5e-3)  # inscribed polygons


def test_unknown_names_list_what_exists():
    with pytest.raises(UnknownNameError, match="available: primitives, household, shapes"):
        object_set("kitchen")
    with pytest.raises(UnknownNameError, match="sphere_r030"):
        load_object("primitives/sphere_r031")
    with pytest.raises(UnknownNameError, match="'<set>/<key>'"):
        load_object("sphere_r030")


def test_missing_packages_name_the_extra(monkeypatch):
    real = importlib.metadata.distribution

    def fake(name):
        if name in ("envpool-assets-mujoco-large", "pybullet"):
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", fake)
    with pytest.raises(MissingExtraError, match=r"equigrasp\[household\]"):
        object_set("household")
    with pytest.raises(MissingExtraError, match=r"equigrasp\[household\]"):
        load_object("household/apple")
    with pytest.raises(MissingExtraError, match=r"equigrasp\[shapes\]"):
        object_set("shapes")
    assert len(object_set("primitives")) == 26  # the default set needs nothing


def test_missing_manifold3d_names_the_shapes_extra(monkeypatch):
    real = shapes_module.importlib.util.find_spec
    monkeypatch.setattr(
        shapes_module.importlib.util, "find_spec", lambda name, *a: None if name == "manifold3d" else real(name, *a)
    )
    with pytest.raises(MissingExtraError, match=r"equigrasp\[shapes\]"):
        shapes_module.load_shape("017")


@needs_household
def test_household_ids_and_sizes_are_stable():
    ids = object_set("household")
    assert len(ids) == 49 and ids[0] == "household/airplane" and ids[-1] == "household/wineglass"
    assert "household/coffeemug" not in ids  # byte-identical copy of mug
    longest = np.array([extents.max() for _, extents in object_sizes("household")])
    assert longest.min() == pytest.approx(0.0400, abs=5e-4) and longest.max() == pytest.approx(0.235, abs=1e-3)


@needs_household
def test_every_household_object_loads_with_shipped_parts():
    sizes = dict(object_sizes("household"))
    for object_id in object_set("household"):
        obj = load_object(object_id)
        np.testing.assert_allclose(obj.extents, sizes[object_id], atol=1e-9)
        parts = obj.convex_parts()
        assert parts and all(p.is_convex for p in parts), object_id
    apple = load_object("household/apple")
    assert len(apple.convex_parts()) == 2
    assert apple.volume == pytest.approx(331.9e-6, rel=1e-3)


@needs_household
def test_household_geom_transform_is_applied():
    # toothpaste's visual geom and contact part are rotated by euler="1.57 0 0": length along y
    toothpaste = load_object("household/toothpaste")
    assert np.argmax(toothpaste.extents) == 1
    hull = trimesh.util.concatenate(toothpaste.convex_parts())
    assert np.argmax(hull.extents) == 1


@needs_shapes
def test_shapes_ids_sizes_and_size_rule():
    start = time.perf_counter()
    ids = object_set("shapes")
    assert time.perf_counter() - start < 0.1  # listing reads no file
    assert len(ids) == 977 and ids[:3] == ["shapes/000", "shapes/001", "shapes/002"]
    assert "shapes/168" not in ids  # empty OBJ
    rows = object_sizes("shapes")
    longest = np.array([extents.max() for _, extents in rows])
    assert longest.min() >= 0.04 - 1e-12 and longest.max() <= 0.20 + 1e-12
    assert 0.10 < np.median(longest) < 0.14  # most shapes keep the URDF scale (0.015)


@needs_shapes
def test_shapes_exclusions_are_exactly_the_open_meshes():
    root = shapes_module.shapes_root()
    open_ones = set()
    for i in range(1000):
        key = f"{i:03d}"
        mesh = trimesh.load(str(root / key / f"{key}.obj"), force="mesh")
        if len(mesh.faces) == 0 or not mesh.is_watertight:
            open_ones.add(key)
    assert open_ones == set(shapes_module.EXCLUDED_KEYS)


@needs_shapes
@pytest.mark.parametrize("key", ["017", "580", "999"])
def test_shapes_load_united_and_match_listed_sizes(key):
    obj = load_object(f"shapes/{key}")
    listed = shapes_module.shape_extents(key)
    np.testing.assert_allclose(obj.extents, listed, rtol=2e-3)
    assert obj.mesh.is_watertight
    raw = trimesh.load(str(shapes_module.shapes_root() / key / f"{key}.obj"), force="mesh")
    assert len(obj.convex_parts()) == len(raw.split(only_watertight=False))  # one part per piece
    # uniting the pieces removes their internal faces: area drops, volume stays (within growth)
    scale = (listed / raw.extents).mean()
    assert obj.mesh.area < raw.area * scale**2
    assert obj.volume == pytest.approx(raw.volume * scale**3, rel=5e-3)


def _same_parts(scaled, base, scale):
    a, b = scaled.convex_parts(), base.convex_parts()
    assert len(a) == len(b)
    for part, base_part in zip(a, b):
        np.testing.assert_allclose(part.vertices, scale * base_part.vertices, atol=1e-12)
        np.testing.assert_array_equal(part.faces, base_part.faces)


def test_a_scaled_instance_is_the_base_scaled_about_its_origin_with_scaled_parts():
    base = load_object("primitives/box_x050_y030_z120")
    scaled = load_object("primitives/box_x050_y030_z120@0.80")
    assert scaled.name == "primitives/box_x050_y030_z120@0.80"
    np.testing.assert_allclose(scaled.extents, 0.8 * base.extents, atol=1e-12)
    np.testing.assert_allclose(scaled.bounds, 0.8 * base.bounds, atol=1e-12)  # about the frame origin
    assert scaled.volume == pytest.approx(0.8**3 * base.volume, rel=1e-9)
    _same_parts(scaled, base, 0.8)
    np.testing.assert_allclose(object_extents("primitives/box_x050_y030_z120@0.80"), scaled.extents, atol=1e-12)


def test_a_scaled_torus_reuses_the_base_decomposition(monkeypatch):
    import equigrasp.objects.model as model

    base = load_object("primitives/torus_r040_t010")  # not convex: CoACD parts (disk cache)
    base_parts = base.convex_parts()
    calls = []
    monkeypatch.setattr(model, "coacd_parts", lambda mesh, params=None: calls.append(mesh) or base_parts)
    scaled = load_object("primitives/torus_r040_t010@1.25")
    assert len(calls) == 1 and np.allclose(calls[0].vertices, base.mesh.vertices)  # of the base mesh, once
    scaled.convex_parts()
    assert len(calls) == 1  # the scaled object's parts are its own shipped parts
    _same_parts(scaled, base, 1.25)


@needs_household
def test_a_scaled_household_object_has_the_scaled_shipped_parts():
    base, scaled = load_object("household/mug"), load_object("household/mug@1.25")
    np.testing.assert_allclose(scaled.extents, 1.25 * base.extents, atol=1e-12)
    _same_parts(scaled, base, 1.25)


def test_scale_suffixes_are_checked_with_the_allowed_form():
    assert split_scale("shapes/000@0.80") == ("shapes/000", 0.8)
    assert split_scale("shapes/000") == ("shapes/000", 1.0)
    assert split_scale("shapes/000@4.00") == ("shapes/000", 4.0)
    assert scaled_object_id("shapes/000", 0.8) == "shapes/000@0.80"
    assert scaled_object_id("shapes/000", 1.0) == "shapes/000"  # the base id is the canonical id
    for bad in ("0.8", "0.800", "5.00", "0.20", "abc", "-1.00", "", "0.80@0.80", " 0.80"):
        with pytest.raises(InvalidInputError, match="exactly 2 decimals in"):
            load_object(f"primitives/sphere_r040@{bad}")
    with pytest.raises(InvalidInputError, match="write 'primitives/sphere_r040'"):
        load_object("primitives/sphere_r040@1.00")
    for bad in (0.1, 4.5):
        with pytest.raises(InvalidInputError, match=r"\[0.25, 4.00\]"):
            scaled_object_id("primitives/sphere_r040", bad)
    with pytest.raises(InvalidInputError, match="already a scaled instance"):
        scaled_object_id("primitives/sphere_r040@0.80", 1.25)
    with pytest.raises(UnknownNameError, match="sphere_r030"):
        load_object("primitives/sphere_r031@0.80")

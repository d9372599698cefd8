"""equigrasp.load: saved folders by method, shipped names, clear errors."""

from __future__ import annotations

import pytest
import torch
from test_data_dataset import random_grasps

import equigrasp
from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.methods.base import OracleGenerator
from equigrasp.pretrained import shipped_models


def test_load_dispatches_on_the_saved_method(tmp_path):
    grasps = random_grasps("shadow", "primitives/sphere_r040", 5, seed=0)
    OracleGenerator(grasps).save_pretrained(tmp_path / "oracle")
    loaded = equigrasp.load(tmp_path / "oracle")
    assert isinstance(loaded, OracleGenerator)
    torch.testing.assert_close(loaded.grasps.joints, grasps.joints)


def test_unknown_names_and_bad_folders_are_clear_errors(tmp_path):
    with pytest.raises(UnknownNameError, match="shipped"):
        equigrasp.load("no-such-model")
    with pytest.raises(InvalidInputError, match="config.json"):
        equigrasp.load(tmp_path)
    (tmp_path / "config.json").write_text('{"method": "alchemy"}')
    with pytest.raises(UnknownNameError, match="known methods"):
        equigrasp.load(tmp_path)


def test_shipped_models_load_by_name(tmp_path, monkeypatch):
    import equigrasp.pretrained as pretrained

    monkeypatch.setattr(pretrained, "SHIPPED_DIR", tmp_path)
    OracleGenerator(random_grasps("shadow", "primitives/sphere_r040", 3, seed=1)).save_pretrained(tmp_path / "demo-oracle")
    (tmp_path / "not-a-model").mkdir()
    assert shipped_models() == ("demo-oracle",)
    assert isinstance(equigrasp.load("demo-oracle"), OracleGenerator)


def test_the_default_model_ships_loads_by_name_and_samples_valid_grasps():
    from equigrasp.pretrained import DEFAULT_MODEL
    from equigrasp.methods.geodexgrasp import GeoDexGrasp
    from equigrasp.objects import load_object

    assert DEFAULT_MODEL in shipped_models()
    model = equigrasp.load(DEFAULT_MODEL)
    assert isinstance(model, GeoDexGrasp) and model.config.hand == "shadow"
    size = (equigrasp.pretrained.SHIPPED_DIR / DEFAULT_MODEL / "model.safetensors").stat().st_size
    assert size <= 25e6
    points, normals = load_object("primitives/cylinder_r030_h120").sample_surface(
        model.config.num_points, generator=torch.Generator().manual_seed(0))
    grasps = model.sample(torch.cat([points, normals], 1), 8, generator=torch.Generator().manual_seed(0))
    assert len(grasps) == 8 and grasps.hand == "shadow"
    limits = model.hand.joint_limits
    assert bool(((grasps.joints >= limits[:, 0]) & (grasps.joints <= limits[:, 1])).all())
    hand_points = model.hand.surface_points(grasps.rotation, grasps.translation, grasps.joints)
    gap = load_object("primitives/cylinder_r030_h120").signed_distance(hand_points.double()).abs().amin(dim=1)
    assert float(gap.max()) < 0.05  # every hand is at the object (its nearest point within 5 cm of the surface)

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


def _merged(base: dict, change: dict) -> dict:
    """``base`` with ``change``'s values, objects merged key by key."""
    return base | {k: _merged(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
                   for k, v in change.items()}


@pytest.mark.parametrize("change, message", [
    ({"weight_rotation": "x"}, "config.weight_rotation must be a number, got 'x'"),
    ({"encoder": "x"}, "config.encoder must be a JSON object of Sim3EncoderConfig fields"),
    ({"ipdf": 5}, "config.ipdf must be a JSON object, got 5"),
    ({"denoiser": "abc"}, "config.denoiser must be a JSON object, got 'abc'"),
    ({"condition_shape": 1}, "config.condition_shape must be true or false"),
    ({"encoder": {"vn": {"knn": "3"}}}, "config.encoder.vn.knn must be an integer"),
    ({"encoder": {"foo": 1}}, r"config.encoder: unknown Sim3EncoderConfig fields \['foo'\]"),
    ({"schedule": {"foo": 1}}, r"config.schedule: unknown NoiseSchedule fields \['foo'\]"),
    ({"ipdf": {"foo": 1}}, "IPDFConfig.* unexpected keyword argument 'foo'"),
    ({"denoiser": {"foo": 1}}, "VNDenoiserConfig.* unexpected keyword argument 'foo'"),
])
def test_bad_config_values_are_errors_naming_the_field(tmp_path, capsys, change, message):
    """Issue 23: these gave tracebacks (TypeError, AttributeError) from inside the config."""
    import json
    import shutil

    from equigrasp.cli import main
    from equigrasp.pretrained import SHIPPED_DIR

    folder = tmp_path / "model"
    shutil.copytree(SHIPPED_DIR / "geodexgrasp-shadow", folder)
    saved = json.loads((folder / "config.json").read_text())
    saved["config"] = _merged(saved["config"], change)
    (folder / "config.json").write_text(json.dumps(saved))
    with pytest.raises(InvalidInputError, match=message):
        equigrasp.load(folder)
    assert main(["sample", "--model", str(folder), "--num", "1", "--out", str(tmp_path / "g.h5")]) == 2
    assert "config" in capsys.readouterr().err

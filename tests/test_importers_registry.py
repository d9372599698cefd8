"""The importer registry and the `equigrasp import` command body."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from test_importers_acronym import random_transforms, write_acronym

from equigrasp.data.importers import (
    IMPORT_FORMATS,
    import_grasps,
    run_import_command,
    shard_name,
)
from equigrasp.errors import UnknownNameError
from equigrasp.grasp import Grasp
from extras import needs_hand


def test_formats_registered():
    assert set(IMPORT_FORMATS) == {"dexgraspnet", "multidex", "dexgraspanything", "acronym"}
    with pytest.raises(UnknownNameError, match="dexgraspnet"):
        import_grasps("graspnet-1billion", ".")


@needs_hand("panda")
def test_run_import_command_writes_loadable_shards(tmp_path, capsys):
    write_acronym(tmp_path / "Mug_a_0.02.h5", random_transforms(4), [1, 0, 0, 1])
    out = tmp_path / "out"
    assert run_import_command("acronym", tmp_path / "Mug_a_0.02.h5", out) == 0
    assert "imported 4 grasps on 1 objects" in capsys.readouterr().out
    index = json.loads((out / "index.json").read_text())
    assert index["objects"]["Mug_a_0.02"] == {"file": "Mug_a_0.02.h5", "hand": "panda",
                                              "grasps": 4, "positives": 2}
    g = Grasp.load(out / "Mug_a_0.02.h5")
    assert g.object_id == "Mug_a_0.02" and torch.equal(g.scores, torch.tensor([1.0, 0.0, 0.0, 1.0]))
    assert np.allclose(g.translation.numpy(), random_transforms(4)[:, :3, 3], atol=1e-6)
    assert sorted(p.name for p in out.iterdir()) == ["Mug_a_0.02.h5", "index.json"]  # no temp files


def test_shard_names_are_safe():
    assert shard_name("sem/Mug 3") == "sem_Mug_3"
    assert shard_name("../../etc") == "_.._etc"


def test_dexgraspnet_shards_round_trip_through_grasp_load(tmp_path):
    from test_importers_dexgraspnet import entry, save_like_dexgraspnet

    rng = np.random.default_rng(5)
    save_like_dexgraspnet(tmp_path / "core-cup-9.npy", [entry(rng, 0.06), entry(rng, 0.1), entry(rng, 0.1)])
    out = tmp_path / "out"
    assert run_import_command("dexgraspnet", tmp_path, out) == 0
    loaded = {p.stem: Grasp.load(p) for p in out.glob("*.h5")}  # validates limits and rotations
    imported = import_grasps("dexgraspnet", tmp_path)
    assert sorted(loaded) == sorted(imported) == ["core-cup-9-scale0.0600", "core-cup-9-scale0.1000"]
    for key, g in imported.items():
        assert torch.equal(loaded[key].joints, g.joints) and torch.equal(loaded[key].rotation, g.rotation)

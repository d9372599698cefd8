"""Every registered method: a few training steps from its tiny config through its train entry,
samples of the declared shapes within the hand's limits and without NaN, and a save/load round
trip through equigrasp.load that gives the same samples (STYLE.md point 7)."""

from __future__ import annotations

import argparse

import pytest
import torch
from test_data_dataset import build_dataset

import equigrasp
from equigrasp.data.dataset import GraspDataset, collate_grasps
from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.methods.registry import get_method, method_names
from equigrasp.methods.training import TrainConfig
from equigrasp.pretrained import load_evaluator

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("registry_data")
    build_dataset(root)
    return root


def cloud_of(data) -> torch.Tensor:
    batch = collate_grasps([GraspDataset(data, "train", num_points=256)[0]])
    return torch.cat([batch["points"][0], batch["normals"][0]], dim=1).float()


def default_options(spec) -> dict:
    """The method's own flags at their defaults, as the train command passes them."""
    parser = argparse.ArgumentParser()
    if spec.add_arguments is not None:
        spec.add_arguments(parser)
    return vars(parser.parse_args([])) | {"val_split": None}


@pytest.mark.parametrize("name", method_names(trainable=True))
def test_every_method_trains_samples_and_round_trips(data, tmp_path, name):
    spec = get_method(name)
    assert spec.tiny is not None, f"method {name} declares no tiny config for this test"
    config = spec.config.from_dict(spec.tiny)
    options = default_options(spec) | {k: 1 for k in default_options(spec) if k.startswith("steps_")}
    train = TrainConfig(batch_size=4, log_every=1, checkpoint_every=1)
    model, steps = spec.train([str(data)], tmp_path / "run", config, train, options, None)
    assert steps and all(value == 1 for value in (steps.values() if isinstance(steps, dict) else [steps]))
    cloud, n = cloud_of(data), 6
    if spec.kind == "evaluator":
        again = load_evaluator(tmp_path / "run" / "model")
        grasps = GraspDataset(data, "train", num_points=256)[0]["grasp"]
        scores = model.score(cloud, grasps, generator=torch.Generator().manual_seed(0))
        assert scores.shape == (len(grasps),) and bool(((scores >= 0) & (scores <= 1)).all())
        assert torch.equal(scores, again.score(cloud, grasps, generator=torch.Generator().manual_seed(0)))
        with pytest.raises(InvalidInputError, match="evaluator"):
            equigrasp.load(tmp_path / "run" / "model")
        return
    again = equigrasp.load(tmp_path / "run" / "model")
    assert type(again) is type(model) and again.config == model.config
    grasps = model.sample(cloud, n, generator=torch.Generator().manual_seed(1))
    hand = model.hand
    assert grasps.hand == config.hand and grasps.rotation.shape == (n, 3, 3) and grasps.translation.shape == (n, 3)
    assert grasps.joints.shape == (n, hand.dof)
    assert all(bool(torch.isfinite(t).all()) for t in (grasps.rotation, grasps.translation, grasps.joints))
    limits = hand.joint_limits
    assert bool(((grasps.joints >= limits[:, 0] - 1e-6) & (grasps.joints <= limits[:, 1] + 1e-6)).all())
    same = again.sample(cloud, n, generator=torch.Generator().manual_seed(1))
    for field in ("rotation", "translation", "joints"):
        assert torch.equal(getattr(grasps, field), getattr(same, field)), field


def test_the_registry_knows_the_methods_and_names_them_in_errors():
    assert {"geodexgrasp", "coupled", "evaluator", "oracle"} <= set(method_names())
    assert "oracle" not in method_names(trainable=True)
    assert method_names("evaluator") == ("evaluator",)
    with pytest.raises(UnknownNameError, match="geodexgrasp"):
        get_method("nomethod")


def test_a_geodexgrasp_model_saved_with_coupled_true_loads_as_the_coupled_baseline(tmp_path):
    import json

    from equigrasp.methods.coupled import CoupledDiffusion
    from equigrasp.methods.geodexgrasp import GeoDexGrasp

    spec = get_method("coupled")
    model = CoupledDiffusion(spec.config.from_dict(spec.tiny))
    model.save_pretrained(tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["method"] == "coupled"
    # what GeoDexGrasp wrote for the coupled variant before the baseline had its own folder
    (tmp_path / "config.json").write_text(json.dumps({"method": "geodexgrasp",
                                                      "config": saved["config"] | {"coupled": True}}))
    again = equigrasp.load(tmp_path)
    assert isinstance(again, CoupledDiffusion)
    torch.testing.assert_close(again.state_dict(), model.state_dict(), rtol=0, atol=0)
    with pytest.raises(InvalidInputError, match="train coupled"):
        GeoDexGrasp.from_pretrained(tmp_path)

"""``equigrasp sample``: a saved model's grasps for an object, written and optionally judged."""

from __future__ import annotations

import json

import pytest
import torch
from test_methods_geodexgrasp import TINY

from equigrasp.cli import main
from equigrasp.grasp import Grasp
from equigrasp.methods.geodexgrasp import GeoDexGrasp, GeoDexGraspConfig

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("tiny_model")
    GeoDexGrasp(GeoDexGraspConfig.from_dict(TINY)).save_pretrained(path)
    return path


def test_sample_writes_the_grasps_and_judges_them(model_dir, tmp_path, capsys):
    out = tmp_path / "g.h5"
    code = main(["sample", "--model", str(model_dir), "--object", "primitives/sphere_r040", "--num", "3", "--out",
                 str(out), "--judge", "--json", "--seed", "2"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    grasps = Grasp.load(out)
    assert len(grasps) == 3 and grasps.hand == "shadow" and grasps.object_id == "primitives/sphere_r040"
    assert summary["grasps"] == 3 and 0.0 <= summary["success_rate"] <= 1.0
    assert (tmp_path / "g_report" / "report.json").is_file()
    again = tmp_path / "h.h5"
    assert main(["sample", "--model", str(model_dir), "--object", "primitives/sphere_r040", "--num", "3", "--out",
                 str(again), "--seed", "2"]) == 0
    assert torch.equal(Grasp.load(again).translation, grasps.translation)  # same seed, same grasps


def test_sample_refuses_bad_requests_clearly(model_dir, tmp_path, capsys):
    assert main(["sample", "--model", "no-such-model", "--out", str(tmp_path / "g.h5")]) == 2
    assert "no model 'no-such-model'" in capsys.readouterr().err
    assert main(["sample", "--model", str(model_dir), "--num", "0", "--out", str(tmp_path / "g.h5")]) == 2
    assert "--num must be a positive integer" in capsys.readouterr().err
    assert main(["sample", "--model", str(model_dir), "--num", "2", "--out", str(tmp_path / "g.txt")]) == 2
    assert "ending in .h5" in capsys.readouterr().err


def test_sample_takes_a_point_cloud_and_refuses_to_judge_it(model_dir, tmp_path, capsys):
    import numpy as np

    rng = np.random.default_rng(0)
    normals = rng.normal(size=(1500, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    np.save(tmp_path / "ball.npy", 40.0 * normals)  # millimetres, no normals
    out = tmp_path / "g.h5"
    assert main(["sample", "--object", str(tmp_path / "ball.npy"), "--num", "4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "millimetres" in printed and "normals: estimated" in printed and "best score first" in printed
    grasps = Grasp.load(out)
    assert grasps.object_id == "file/ball" and bool((grasps.scores[:-1] >= grasps.scores[1:]).all())
    # the shipped model's hands are at the 40 mm ball: the cloud was read in metres after the unit guess
    assert float(grasps.translation.norm(dim=1).max()) < 0.5
    assert main(["sample", "--model", str(model_dir), "--object", str(tmp_path / "ball.npy"), "--judge",
                 "--out", str(out)]) == 2
    assert "needs its mesh" in capsys.readouterr().err


def test_sample_names_hands_and_methods_without_a_model(model_dir, tmp_path, capsys):
    assert main(["sample", "--model", str(model_dir), "--hand", "allegro", "--out", str(tmp_path / "g.h5")]) == 2
    assert "makes shadow grasps, not allegro" in capsys.readouterr().err
    assert main(["sample", "--method", "gdn", "--out", str(tmp_path / "g.h5")]) == 2
    assert "no shipped gdn model for hand 'shadow'" in capsys.readouterr().err

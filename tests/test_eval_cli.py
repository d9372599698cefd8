"""`run_eval_command` end to end on a few grasps, and the shake-test adapter."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import pytest
import torch
from test_eval_report import FacingGenerator

from equigrasp.errors import InvalidInputError
from equigrasp.cli.eval import run_eval_command
from equigrasp.eval.shake import outcome_from_shake, shake_judge
from equigrasp.objects import load_object

OBJECT = "primitives/sphere_r030"


@pytest.fixture(scope="module")
def grasp_file(tmp_path_factory):
    cloud, _ = load_object(OBJECT).sample_surface(256, generator=torch.Generator().manual_seed(0))
    grasps = FacingGenerator().sample(cloud, 3, generator=torch.Generator().manual_seed(1))
    path = tmp_path_factory.mktemp("grasps") / "three.h5"
    dataclasses.replace(grasps, object_id=OBJECT).save(path)
    return path


def test_eval_command_writes_report_and_json(grasp_file, tmp_path):
    out = io.StringIO()
    assert run_eval_command(grasp_file, None, "default", True, tmp_path / "r", stdout=out) == 0
    data = json.loads(out.getvalue())
    assert data["settings"]["preset"] == "default" and data["settings"]["judge"] == "shake:default"
    assert data["summary"]["n_grasps"] == 3
    assert set(data["summary"]["direction_rates"]) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    assert (tmp_path / "r" / "report.md").is_file() and (tmp_path / "r" / "success_by_object.png").is_file()
    text = io.StringIO()
    run_eval_command(grasp_file, OBJECT, "dexgraspbench", False, tmp_path / "t", stdout=text)
    lines = text.getvalue().splitlines()
    assert lines[0].startswith("three.h5: 3 grasps of hand shadow") and "dexgraspbench" in lines[0]
    assert lines[-1].startswith("wrote ")


def test_eval_command_needs_an_object(tmp_path):
    cloud, _ = load_object(OBJECT).sample_surface(64, generator=torch.Generator().manual_seed(0))
    path = tmp_path / "anonymous.h5"
    FacingGenerator().sample(cloud, 1, generator=torch.Generator().manual_seed(1)).save(path)
    with pytest.raises(InvalidInputError, match="--object"):
        run_eval_command(path, None, "default", False, tmp_path / "r")


def test_shake_results_map_onto_judge_outcomes():
    from equigrasp.sim.config import DIRECTIONS
    from equigrasp.sim.shake import DirectionResult, ShakeResult

    def result(passed):
        directions = tuple(DirectionResult(name, p, 0.001 * i, np.radians(i), 1.0)
                           for i, ((name, _), p) in enumerate(zip(DIRECTIONS, passed)))
        return ShakeResult(all(passed), "passed" if all(passed) else "push", 0.0, (), 0.0, 0.0, directions)

    outcome = outcome_from_shake([result([True] * 6), result([True, False] + [True] * 4)])
    assert outcome.success.tolist() == [True, False]
    assert outcome.direction_success[:, 1].tolist() == [True, False]
    assert outcome.direction_names == ("+x", "-x", "+y", "-y", "+z", "-z")
    np.testing.assert_allclose(outcome.rotation_deg[0], np.arange(6.0))
    np.testing.assert_allclose(outcome.displacement_m[1], 0.001 * np.arange(6.0))


def test_shake_judge_gives_the_same_verdicts_on_every_backend(grasp_file):
    from equigrasp.grasp import Grasp

    grasps = Grasp.load(grasp_file)
    obj = load_object(OBJECT)
    pooled = shake_judge("default", workers=2, progress=False)(grasps, obj)
    serial = shake_judge("default", backend="serial", progress=False)(grasps, obj)
    assert pooled.success.tolist() == serial.success.tolist()
    np.testing.assert_array_equal(pooled.displacement_m, serial.displacement_m)


def test_eval_and_export_read_a_millimetre_mesh_with_units(tmp_path, capsys):
    """Issue 23: the unit hint said --units mm, which eval and export did not have."""
    import trimesh

    from equigrasp.cli import main

    mesh = load_object(OBJECT).mesh.copy()
    mesh.export(tmp_path / "ball_m.stl")
    mesh.apply_scale(1000.0)
    mesh.export(tmp_path / "ball_mm.stl")
    cloud, _ = load_object(OBJECT).sample_surface(64, generator=torch.Generator().manual_seed(0))
    grasps = tmp_path / "one.h5"
    FacingGenerator().sample(cloud, 1, generator=torch.Generator().manual_seed(1)).save(grasps)

    def summary(mesh_file, *units):
        assert main(["eval", "--grasps", str(grasps), "--object", str(tmp_path / mesh_file), *units, "--json",
                     "--out", str(tmp_path / f"r_{mesh_file}{''.join(units)}")]) == 0
        s = json.loads(capsys.readouterr().out)["summary"]
        return s["success_rate"], s["penetration_mean_mm"], s["contacts_per_grasp"]

    in_metres = summary("ball_m.stl", "--units", "m")
    assert summary("ball_mm.stl", "--units", "mm") == in_metres
    assert summary("ball_mm.stl") == in_metres  # auto, as `equigrasp sample` reads it
    assert main(["eval", "--grasps", str(grasps), "--object", str(tmp_path / "ball_mm.stl"), "--units", "m"]) == 2
    assert "--units mm" in capsys.readouterr().err
    assert main(["export", "--format", "dexgraspbench", "--grasps", str(grasps), "--object",
                 str(tmp_path / "ball_mm.stl"), "--units", "mm", "--out", str(tmp_path / "bench")]) == 0
    assert "wrote 1 DexGraspBench grasp files" in capsys.readouterr().out
    written = trimesh.load(next((tmp_path / "bench").rglob("simplified.obj")), force="mesh")
    np.testing.assert_allclose(written.extents, load_object(OBJECT).extents, rtol=1e-3)  # in metres

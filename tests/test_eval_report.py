"""evaluate() end to end with a toy generator and judge; report files written and parseable."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
import torch
from PIL import Image

from equigrasp.data.synthesis.init import facing_pose
from equigrasp.errors import InvalidInputError
from equigrasp.eval import EvalConfig, JudgeOutcome, Progress, Report, evaluate
from equigrasp.geometry.so3 import exp as so3_exp
from equigrasp.grasp import Grasp
from equigrasp.hands import get_hand
from equigrasp.objects import load_object

OBJECTS = ("primitives/sphere_r030", "primitives/box_x060_y060_z060")


class FacingGenerator:
    """The open hand facing the object's +x side (:func:`facing_pose`, 3 cm away), moved 0-6 cm
    toward it, fingers closed a little at random, turned a little about its root."""

    def __init__(self):
        self.hand = get_hand("shadow")

    def sample(self, cloud, n, *, generator):
        R, t, q = facing_pose(self.hand, _Bounds(cloud))
        push = 0.06 * torch.rand(n, generator=generator)
        turn = so3_exp(0.2 * torch.randn(n, 3, generator=generator))
        joints = q.expand(n, -1) + 0.3 * torch.rand(n, self.hand.dof, generator=generator)
        limits = self.hand.joint_limits
        joints = torch.minimum(torch.maximum(joints, limits[:, 0]), limits[:, 1])
        translation = t - push[:, None] * torch.tensor([1.0, 0.0, 0.0])
        return Grasp("shadow", turn @ R, translation, joints, self.hand.joint_names)


class _Bounds:
    def __init__(self, cloud):
        self.bounds = np.stack([cloud[:, :3].min(0).values.numpy(), cloud[:, :3].max(0).values.numpy()])


def toy_judge(grasp, obj):
    """+x passes when the root is more than 2 cm closer than the facing pose, -x more than 3 cm;
    the other directions always pass."""
    hand = get_hand("shadow")
    _, t, _ = facing_pose(hand, obj)
    closer = (t[0, 0] - grasp.translation[:, 0]).numpy()
    direction = np.ones((len(grasp), 6), dtype=bool)
    direction[:, 0] = closer > 0.02
    direction[:, 1] = closer > 0.03
    return JudgeOutcome(direction.all(1), direction_success=direction,
                        displacement_m=np.zeros((len(grasp), 6)), rotation_deg=np.zeros((len(grasp), 6)))


@pytest.fixture(scope="module")
def report() -> Report:
    references = {}
    gen = FacingGenerator()
    for name in OBJECTS:
        cloud, _ = load_object(name).sample_surface(512, generator=torch.Generator().manual_seed(1))
        references[name] = gen.sample(cloud, 6, generator=torch.Generator().manual_seed(9))
    return evaluate(gen, OBJECTS, judge=toy_judge, n=8, generator=torch.Generator().manual_seed(0),
                    references=references, config=EvalConfig(cloud_points=512, progress=False))


def test_summary_is_consistent_with_objects(report):
    s = report.summary
    assert s["n_objects"] == 2 and s["n_grasps"] == 16
    successes = [v for o in report.objects for v in o.per_grasp["success"]]
    assert s["success_rate"] == pytest.approx(np.mean(successes))
    assert s["direction_rates"]["+y"] == 1.0 and s["direction_rates"]["-x"] <= s["direction_rates"]["+x"]
    depths = [d for o in report.objects for d in o.per_grasp["penetration_mm"]]
    assert s["penetration_max_mm"] == pytest.approx(max(depths))
    for o in report.objects:
        m = o.metrics
        assert 0.0 <= m["coverage"] <= 1.0 and m["emd"]["emd"] >= 0.0
        assert m["sample_time_per_grasp_s"] > 0 and m["judge_time_per_grasp_s"] >= 0
        assert len(o.per_grasp["q1"]) == 8 and all(q >= 0 for q in o.per_grasp["q1"])
        assert "friction_violation_rate" not in m  # these grasps carry no forces
        assert len(m["diversity"]["pca_cumulative"]) == 5
    assert len(s["pca_cumulative"]) == 5


def test_deterministic_under_a_seed(report):
    again = evaluate(FacingGenerator(), OBJECTS[:1], judge=toy_judge, n=8,
                     generator=torch.Generator().manual_seed(0), config=EvalConfig(cloud_points=512))
    first = report.objects[0]
    assert again.objects[0].per_grasp["success"] == first.per_grasp["success"]
    np.testing.assert_allclose(again.objects[0].per_grasp["penetration_mm"], first.per_grasp["penetration_mm"])


def test_report_files_are_written_and_parseable(report, tmp_path):
    written = report.write(tmp_path / "out")
    assert set(written) == {"json", "markdown", "success_plot", "penetration_plot"}
    data = json.loads(written["json"].read_text())  # strict JSON: no NaN
    assert data["summary"]["n_grasps"] == 16 and len(data["objects"]) == 2
    loaded = Report.load(written["json"])
    assert loaded.objects[1].object_id == OBJECTS[1]
    assert loaded.summary["success_rate"] == pytest.approx(report.summary["success_rate"])
    markdown = written["markdown"].read_text()
    for name in OBJECTS:
        assert any(line.startswith(f"| {name} | 8 |") for line in markdown.splitlines())
    assert "![success_by_object.png](success_by_object.png)" in markdown
    for key in ("success_plot", "penetration_plot"):
        with Image.open(written[key]) as image:
            assert image.format == "PNG" and image.size[0] > 100
    assert not list((tmp_path / "out").glob(".*tmp"))  # atomic writes left no temporaries


def test_grasp_sets_without_a_judge(tmp_path):
    gen = FacingGenerator()
    obj = load_object(OBJECTS[0])
    cloud, _ = obj.sample_surface(256, generator=torch.Generator().manual_seed(2))
    grasps = gen.sample(cloud, 5, generator=torch.Generator().manual_seed(3))
    whole = evaluate({obj.name: grasps}, [(obj, cloud)], n=None)
    assert whole.objects[0].n_grasps == 5 and "success_rate" not in whole.summary
    assert whole.objects[0].metrics["diversity"]["over"] == "all grasps"
    oracle = evaluate({obj.name: grasps}, [obj], n=3, generator=torch.Generator().manual_seed(0))
    assert oracle.objects[0].n_grasps == 3
    written = whole.write(tmp_path)
    assert "success_plot" not in written and written["penetration_plot"].is_file()
    with pytest.raises(InvalidInputError, match="no grasps given"):
        evaluate({"other": grasps}, [obj], n=None)
    with pytest.raises(InvalidInputError, match="object ids"):
        evaluate(gen, [42], n=2)


def test_json_has_no_nan(tmp_path):
    r = Report("m", "toy", {"x": math.nan}, {"n_objects": 0, "n_grasps": 0, "v": float("inf")}, [])
    assert r.to_dict()["settings"]["x"] is None and r.to_dict()["summary"]["v"] is None


def test_progress_printer():
    stream = io.StringIO()
    ticks = iter(range(100))
    with Progress(20, "judge", stream=stream, enabled=True, clock=lambda: float(next(ticks))) as p:
        for _ in range(20):
            p(1)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 11 and lines[0].startswith("judge 1/20") and lines[-1].startswith("judge 20/20 (100%)")
    silent = io.StringIO()
    Progress(5, stream=silent, enabled=False)(5)
    assert silent.getvalue() == ""

"""``equigrasp sample``: a saved model's grasps for an object, written and optionally judged."""

from __future__ import annotations

import json
import subprocess
import sys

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


def test_points_below_the_models_need_is_a_user_facing_error(tmp_path, capsys):
    """The shipped model makes 64 point tokens: fewer points is its own error, not an internal class's."""
    out = str(tmp_path / "g.h5")
    assert main(["sample", "--points", "20", "--num", "1", "--rank", "none", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "--points must be at least 64 for this model, got 20" in err and "VNTokenEncoder" not in err
    assert main(["sample", "--points", "64", "--num", "1", "--rank", "none", "--out", out]) == 0


# Runs `equigrasp sample --points 100000000` under an address-space limit of what the process holds
# after its imports + 2 GB (a normal run takes ~0.5 GB): drawing that cloud needs ~25 GB, so only a
# refusal before drawing exits 2 here (an allocation fails with a traceback instead).
_HUGE_POINTS_UNDER_LIMIT = """
import resource, sys, torch
from equigrasp.cli import main
from equigrasp.errors import InvalidInputError
from equigrasp.objects.inputs import builtin_input
held = int(next(l for l in open("/proc/self/status") if l.startswith("VmSize")).split()[1]) * 1024
resource.setrlimit(resource.RLIMIT_AS, (held + (2 << 30), resource.getrlimit(resource.RLIMIT_AS)[1]))
print("exit", main(["sample", "--points", "100000000", "--num", "1", "--rank", "none", "--out", sys.argv[1]]))
try:
    builtin_input(None, points=100_000_000, generator=torch.Generator())
except InvalidInputError as exc:
    print("builtin_input refused:", exc)
"""


def test_points_has_an_upper_bound_checked_before_drawing(tmp_path):
    done = subprocess.run([sys.executable, "-c", _HUGE_POINTS_UNDER_LIMIT, str(tmp_path / "g.h5")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "exit 2" in done.stdout and "--points is at most 1,000,000" in done.stderr, (done.stdout, done.stderr)
    assert "builtin_input refused: --points is at most 1,000,000" in done.stdout
    assert not (tmp_path / "g.h5").exists()


def test_an_unwritable_out_is_refused_before_sampling(model_dir, tmp_path, capsys, monkeypatch):
    """Issue 23: --out into a folder that cannot be written failed with a traceback after sampling."""
    from equigrasp import api

    def never(*args, **kwargs):
        raise AssertionError("sampled before checking --out")

    monkeypatch.setattr(api, "sample_grasps", never)
    (tmp_path / "a_file").write_text("")
    (tmp_path / "folder.h5").mkdir()
    for out, message in [(tmp_path / "a_file" / "g.h5", "cannot be written"), (tmp_path / "folder.h5", "is a folder"),
                         ("/proc/equigrasp-test/g.h5", "cannot be written")]:
        assert main(["sample", "--model", str(model_dir), "--num", "1", "--out", str(out)]) == 2
        assert message in capsys.readouterr().err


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


def test_combined_scores_standardise_and_weigh_the_two():
    from equigrasp.api import combined_scores

    p = torch.tensor([0.5, 0.9, 0.1, 0.5])  # logits 0, 2.197, -2.197, 0: z = 0, 1.414, -1.414, 0
    energy = torch.tensor([-3.0, -1.0, -1.0, -3.0])  # z = -1, 1, 1, -1
    got = combined_scores(p, energy, weight=0.5)
    torch.testing.assert_close(got, torch.tensor([-0.5, 2 ** 0.5 + 0.5, -(2 ** 0.5) + 0.5, -0.5], dtype=torch.float64))
    assert combined_scores(torch.tensor([0.7]), torch.tensor([-2.0])).tolist() == [0.0]  # one grasp: nothing to rank
    # the evaluator's order alone at weight 0; the energy breaks the evaluator's tie at 0.5
    assert torch.argsort(combined_scores(p, energy, weight=0.0), descending=True, stable=True).tolist()[:2] == [1, 0]


def test_sample_ranks_by_the_evaluator_the_energy_or_not_at_all(model_dir, tmp_path, capsys):
    from test_models_evaluator import TINY as TINY_EVALUATOR

    from equigrasp.models.evaluator import GraspEvaluator

    torch.manual_seed(0)
    evaluator_dir = GraspEvaluator(TINY_EVALUATOR).save_pretrained(tmp_path / "evaluator")
    common = ["sample", "--model", str(model_dir), "--object", "primitives/sphere_r040", "--num", "6", "--seed", "4"]
    files = {}
    for rank in ("none", "energy", "evaluator", "evaluator+energy"):
        files[rank] = tmp_path / f"{rank}.h5"
        extra = ["--evaluator", str(evaluator_dir)] if rank.startswith("evaluator") else []
        assert main(common + ["--rank", rank, "--out", str(files[rank])] + extra) == 0
    unranked, by_energy, by_evaluator = (Grasp.load(files[r]) for r in ("none", "energy", "evaluator"))
    assert unranked.scores is None  # the model's own order, unscored
    for ranked in (by_energy, by_evaluator):
        assert bool((ranked.scores[:-1] >= ranked.scores[1:]).all())  # best first
        # the same six grasps, reordered
        assert sorted(ranked.translation[:, 0].tolist()) == sorted(unranked.translation[:, 0].tolist())
    assert bool(((by_evaluator.scores > 0) & (by_evaluator.scores < 1)).all())  # probabilities
    assert by_energy.scores.tolist() != by_evaluator.scores.tolist()
    both = Grasp.load(files["evaluator+energy"])  # standardised scores summed: mean 0 over the object's grasps
    assert bool((both.scores[:-1] >= both.scores[1:]).all()) and abs(float(both.scores.mean())) < 1e-5
    assert sorted(both.translation[:, 0].tolist()) == sorted(unranked.translation[:, 0].tolist())
    capsys.readouterr()
    assert main(common + ["--rank", "energy", "--evaluator", str(evaluator_dir), "--out", str(tmp_path / "x.h5")]) == 2
    assert "--evaluator is used only by --rank evaluator" in capsys.readouterr().err
    assert main(common + ["--rank", "evaluator", "--evaluator", str(model_dir), "--out", str(tmp_path / "x.h5")]) == 2
    assert "not a grasp evaluator" in capsys.readouterr().err
    assert main(common + ["--model", str(evaluator_dir), "--out", str(tmp_path / "x.h5")]) == 2
    assert "is a grasp evaluator, not a grasp generator" in capsys.readouterr().err


def test_sample_keeps_the_best_of_more_candidates_and_polishes_only_those(model_dir, tmp_path, capsys):
    common = ["sample", "--model", str(model_dir), "--object", "primitives/sphere_r040", "--seed", "4",
              "--rank", "energy"]
    assert main(common + ["--num", "6", "--out", str(tmp_path / "all.h5")]) == 0
    assert main(common + ["--num", "2", "--candidates", "6", "--out", str(tmp_path / "best.h5")]) == 0
    everything, best = Grasp.load(tmp_path / "all.h5"), Grasp.load(tmp_path / "best.h5")
    assert len(best) == 2
    torch.testing.assert_close(best.translation, everything.translation[:2])  # the same draws, the best two
    assert main(common + ["--num", "2", "--candidates", "6", "--refine", "3", "--out", str(tmp_path / "pol.h5")]) == 0
    polished = Grasp.load(tmp_path / "pol.h5")
    assert len(polished) == 2 and torch.equal(polished.scores, best.scores)  # ranked before the polish
    assert not torch.equal(polished.joints, best.joints)
    capsys.readouterr()
    assert main(common + ["--num", "4", "--candidates", "3", "--out", str(tmp_path / "x.h5")]) == 2
    assert "--candidates must be an integer from --num (4)" in capsys.readouterr().err
    assert main(common[:-2] + ["--rank", "none", "--num", "2", "--candidates", "3", "--out", str(tmp_path / "x.h5")]) == 2
    assert "needs a ranking" in capsys.readouterr().err

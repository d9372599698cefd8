"""The GraspGenerator protocol and the oracle baseline."""

from __future__ import annotations

import json

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.grasp import Grasp
from equigrasp.methods import GraspGenerator, OracleGenerator, check_cloud, draw_indices


def grasp_set(b: int = 7, k: int = 4, seed: int = 0) -> Grasp:
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(b, 3, 3, generator=g))
    q = q * torch.linalg.det(q)[:, None, None].sign()  # proper rotations
    return Grasp("toy", q, torch.randn(b, 3, generator=g), torch.rand(b, k, generator=g),
                 tuple(f"j{i}" for i in range(k)), object_id="toy/object")


def test_oracle_satisfies_the_protocol():
    oracle = OracleGenerator(grasp_set())
    assert isinstance(oracle, GraspGenerator)
    assert not isinstance(object(), GraspGenerator)
    loss, logs = oracle.loss({})
    assert float(loss) == 0.0 and logs == {}


def test_oracle_is_deterministic_under_a_seed():
    oracle = OracleGenerator(grasp_set())
    a = oracle.sample(None, 5, generator=torch.Generator().manual_seed(3))
    b = oracle.sample(None, 5, generator=torch.Generator().manual_seed(3))
    c = oracle.sample(None, 5, generator=torch.Generator().manual_seed(4))
    torch.testing.assert_close(a.joints, b.joints, rtol=0, atol=0)
    assert not torch.equal(a.joints, c.joints)
    # every returned grasp is one of the set, none twice (n <= set size)
    rows = [int((oracle.grasps.joints == row).all(dim=1).nonzero()[0, 0]) for row in a.joints]
    assert len(set(rows)) == 5


def test_draw_indices_balances_repeats():
    index = draw_indices(4, 10, torch.Generator().manual_seed(0))
    counts = torch.bincount(index, minlength=4)
    assert counts.sum() == 10 and counts.min() >= 2 and counts.max() <= 3
    assert sorted(draw_indices(6, 6, torch.Generator().manual_seed(1)).tolist()) == list(range(6))
    assert len(draw_indices(3, 0, None)) == 0
    with pytest.raises(InvalidInputError, match="empty set"):
        draw_indices(0, 2, None)


def shadow_set(b: int = 7, seed: int = 0) -> Grasp:
    """Valid ShadowHand grasps (what a grasp file may hold)."""
    from equigrasp.hands import get_hand

    hand = get_hand("shadow")
    toy = grasp_set(b, hand.dof, seed)
    lo, hi = hand.joint_limits.T
    return Grasp("shadow", toy.rotation, toy.translation, lo + (hi - lo) * toy.joints, tuple(hand.joint_names),
                 object_id="primitives/sphere_r040")


def test_oracle_round_trip(tmp_path):
    oracle = OracleGenerator(shadow_set())
    oracle.save_pretrained(tmp_path / "oracle")
    loaded = OracleGenerator.from_pretrained(tmp_path / "oracle")
    torch.testing.assert_close(loaded.grasps.rotation, oracle.grasps.rotation, rtol=0, atol=1e-7)
    assert loaded.grasps.joint_names == oracle.grasps.joint_names
    with pytest.raises(InvalidInputError, match="config.json"):
        OracleGenerator.from_pretrained(tmp_path / "missing")


def test_cloud_checks():
    check_cloud(torch.zeros(10, 6), "t")
    for bad in (torch.zeros(10, 4), torch.zeros(0, 3), torch.zeros(10, 3, dtype=torch.long),
                torch.full((4, 3), float("nan"))):
        with pytest.raises(InvalidInputError, match="cloud"):
            check_cloud(bad, "t")
    with pytest.raises(InvalidInputError, match="cloud"):
        OracleGenerator(grasp_set()).sample(torch.zeros(5, 2), 2, generator=None)


def _oracle_folder(tmp_path, config, grasps=None):
    folder = tmp_path / "oracle"
    folder.mkdir(exist_ok=True)
    if grasps is not None:
        grasps.save(folder / "grasps.h5", validate=False)
    (folder / "config.json").write_text(json.dumps(config))
    return folder


def test_oracle_loads_only_valid_grasp_files_inside_its_folder(tmp_path):
    """Issue 23: an oracle's grasps were loaded unchecked, so `sample` wrote NaN joints."""
    bad = shadow_set()
    bad.joints[2, 5] = float("nan")
    folder = _oracle_folder(tmp_path, {"method": "oracle", "grasps": "grasps.h5"}, bad)
    with pytest.raises(InvalidInputError, match="joints of grasp 2 is not finite"):
        OracleGenerator.from_pretrained(folder)
    outside = shadow_set().save(tmp_path / "elsewhere.h5")
    for grasps, message in [(str(outside), "inside the model folder"), ("../elsewhere.h5", "inside the model folder"),
                            (None, "'grasps' must name the grasp file"), (5, "'grasps' must name the grasp file"),
                            (".", "not a file"), ("missing.h5", "not a file")]:
        config = {"method": "oracle"} | ({} if grasps is None else {"grasps": grasps})
        with pytest.raises(InvalidInputError, match=message):
            OracleGenerator.from_pretrained(_oracle_folder(tmp_path, config))
    with pytest.raises(InvalidInputError, match="unknown keys"):
        OracleGenerator.from_pretrained(_oracle_folder(tmp_path, {"method": "oracle", "grasps": "g.h5", "x": 1}))


def test_a_sampled_oracle_file_is_one_equigrasp_reads(tmp_path, capsys):
    from equigrasp.cli import main

    folder = _oracle_folder(tmp_path, {"method": "oracle", "grasps": "grasps.h5"}, shadow_set())
    out = tmp_path / "g.h5"
    assert main(["sample", "--model", str(folder), "--num", "3", "--rank", "none", "--out", str(out)]) == 0
    assert len(Grasp.load(out)) == 3
    bad = shadow_set()
    bad.joints[:, 0] = float("nan")
    bad.save(folder / "grasps.h5", validate=False)
    assert main(["sample", "--model", str(folder), "--num", "3", "--rank", "none", "--out", str(tmp_path / "h.h5")]) == 2
    assert "not finite" in capsys.readouterr().err and not (tmp_path / "h.h5").exists()


def test_grasp_files_are_checked_before_they_are_written(tmp_path):
    bad = shadow_set()
    bad.rotation[1] = 0.0
    with pytest.raises(InvalidInputError, match=r"refusing to write .*rotation of grasp 1 is not a rotation"):
        bad.save(tmp_path / "g.h5")
    assert not (tmp_path / "g.h5").exists()

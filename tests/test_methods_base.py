"""The GraspGenerator protocol and the oracle baseline."""

from __future__ import annotations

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


def test_oracle_round_trip(tmp_path):
    oracle = OracleGenerator(grasp_set())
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

"""Sim3: x' = s R x + t; compose, inverse, identity and the 4x4 form agree."""

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry import Sim3, random_rotation


def _random_sim3(n, seed):
    g = torch.Generator().manual_seed(seed)
    scale = 0.5 + torch.rand(n, generator=g, dtype=torch.float64)
    return Sim3(scale, random_rotation(n, g, torch.float64), torch.randn(n, 3, generator=g, dtype=torch.float64))


def test_apply_formula_and_matrix():
    T = _random_sim3(4, 0)
    p = torch.randn(4, 10, 3, dtype=torch.float64)
    expected = T.scale[:, None, None] * torch.einsum("bij,bnj->bni", T.rotation, p) + T.translation[:, None]
    torch.testing.assert_close(T.apply(p), expected)
    p_h = torch.cat([p, torch.ones(4, 10, 1, dtype=torch.float64)], -1)
    torch.testing.assert_close((p_h @ T.to_matrix().transpose(-1, -2))[..., :3], expected)


def test_compose_inverse_identity():
    A, B = _random_sim3(4, 1), _random_sim3(4, 2)
    p = torch.randn(4, 10, 3, dtype=torch.float64)
    torch.testing.assert_close((A @ B).apply(p), A.apply(B.apply(p)))
    torch.testing.assert_close(A.inverse().apply(A.apply(p)), p)
    torch.testing.assert_close((A @ A.inverse()).to_matrix(), Sim3.identity((4,), torch.float64).to_matrix())
    torch.testing.assert_close(Sim3.identity((4,), torch.float64).apply(p), p)
    assert Sim3.identity().batch_shape == ()


def test_validation():
    with pytest.raises(InvalidInputError, match="batch shape"):
        Sim3(torch.ones(3), torch.eye(3).expand(2, 3, 3), torch.zeros(2, 3))
    with pytest.raises(InvalidInputError, match="> 0"):
        Sim3(-torch.ones(2), torch.eye(3).expand(2, 3, 3), torch.zeros(2, 3))

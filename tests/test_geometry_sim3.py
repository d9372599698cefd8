"""Sim3: x' = s R x + t; compose, inverse, identity and the 4x4 form agree."""

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry import Sim3, random_rotation


def _random_sim3(n, seed):
    g = torch.Generator().manual_seed(seed)
    scale = 0.5 + torch.rand(n, generator=g, dtype=torch.float64)
    rotation = random_rotation(n, generator=g, dtype=torch.float64)
    return Sim3(scale, rotation, torch.randn(n, 3, generator=g, dtype=torch.float64))


def test_apply_formula_and_matrix():
    T = _random_sim3(4, 0)
    p = torch.randn(4, 10, 3, generator=torch.Generator().manual_seed(10), dtype=torch.float64)
    expected = T.scale[:, None, None] * torch.einsum("bij,bnj->bni", T.rotation, p) + T.translation[:, None]
    torch.testing.assert_close(T.apply(p), expected)
    p_h = torch.cat([p, torch.ones(4, 10, 1, dtype=torch.float64)], -1)
    torch.testing.assert_close((p_h @ T.to_matrix().transpose(-1, -2))[..., :3], expected)


def test_compose_inverse_identity():
    A, B = _random_sim3(4, 1), _random_sim3(4, 2)
    p = torch.randn(4, 10, 3, generator=torch.Generator().manual_seed(11), dtype=torch.float64)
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


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf")])
def test_non_positive_or_non_finite_scale_is_rejected(scale):
    with pytest.raises(InvalidInputError, match="> 0"):
        Sim3(scale, torch.eye(3).expand(2, 3, 3), torch.zeros(2, 3))
    with pytest.raises(InvalidInputError, match="> 0"):
        Sim3(torch.tensor([1.0, scale]), torch.eye(3).expand(2, 3, 3), torch.zeros(2, 3))


def test_scalar_scale_broadcasts():
    T = _random_sim3(4, 3)
    p = torch.randn(4, 10, 3, generator=torch.Generator().manual_seed(12), dtype=torch.float64)
    full = Sim3(torch.full((4,), 2.0, dtype=torch.float64), T.rotation, T.translation)
    for scale in (2.0, 2, torch.tensor(2.0, dtype=torch.float64), torch.tensor(2.0)):
        S = Sim3(scale, T.rotation, T.translation)
        assert S.scale.shape == (4,) and S.scale.dtype == torch.float64
        torch.testing.assert_close(S.apply(p), full.apply(p))
    torch.testing.assert_close((S @ S.inverse()).to_matrix(), Sim3.identity((4,), torch.float64).to_matrix())
    assert Sim3(1.0, torch.eye(3), torch.zeros(3)).batch_shape == ()


def test_improper_or_non_orthonormal_rotation_is_rejected():
    T = _random_sim3(3, 4)
    mirror = T.rotation.clone()
    mirror[1] = mirror[1] @ torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))
    with pytest.raises(InvalidInputError, match="det -1"):
        Sim3(T.scale, mirror, T.translation)
    with pytest.raises(InvalidInputError, match="orthonormal"):
        Sim3(T.scale, 2.0 * T.rotation, T.translation)  # scale folded into R
    sheared = T.rotation.clone()
    sheared[0, 0, 1] += 1e-3
    with pytest.raises(InvalidInputError, match="orthonormal"):
        Sim3(T.scale, sheared, T.translation)
    with pytest.raises(InvalidInputError, match="orthonormal"):
        Sim3(T.scale, torch.full((3, 3, 3), float("nan"), dtype=torch.float64), T.translation)
    # rounding of float32 compositions is tolerated
    R32 = random_rotation(200, generator=torch.Generator().manual_seed(5))
    chain = Sim3(1.0, R32[0], torch.zeros(3))
    for k in range(1, 200):
        chain = chain @ Sim3(1.0, R32[k], torch.zeros(3))
    assert chain.rotation.dtype == torch.float32

"""SE(3) exp/log against the 4x4 matrix exponential, SO(3) Jacobians against finite differences."""

import math

import pytest
import torch

from equigrasp.geometry import se3, so3


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def _twists(n, seed, angle=None):
    g = _gen(seed)
    xi = torch.randn(n, 6, generator=g, dtype=torch.float64)
    if angle is None:  # angles uniform in [0, 3): log returns the same twist only below pi
        angle = 3.0 * torch.rand(n, 1, generator=g, dtype=torch.float64)
    xi[:, 3:] = xi[:, 3:] / xi[:, 3:].norm(dim=-1, keepdim=True) * angle
    return xi


def _twist_matrix(xi):
    T = torch.zeros(*xi.shape[:-1], 4, 4, dtype=xi.dtype)
    T[..., :3, :3] = so3.hat(xi[..., 3:])
    T[..., :3, 3] = xi[..., :3]
    return T


@pytest.mark.parametrize("angle", [None, 0.0, 1e-9, 1e-4, 0.49, 0.51, 2.0, math.pi - 1e-6])
def test_exp_matches_matrix_exponential_and_log_inverts(angle):
    xi = _twists(200, 1, angle)
    R, t = se3.se3_exp(xi)
    ref = torch.linalg.matrix_exp(_twist_matrix(xi))
    torch.testing.assert_close(se3.se3_to_matrix(R, t), ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(se3.se3_log(R, t), xi, atol=1e-9 if angle and angle > 3 else 1e-12, rtol=0)


def _numeric_jacobian(f, phi, h=1e-6):
    cols = []
    for i in range(3):
        e = torch.zeros(3, dtype=phi.dtype)
        e[i] = h
        cols.append((f(phi, e) - f(phi, -e)) / (2 * h))
    return torch.stack(cols, dim=-1)


@pytest.mark.parametrize("angle", [0.0, 1e-5, 0.3, 0.5, 1.2, 3.0])
def test_jacobians_match_finite_differences(angle):
    phi = so3.exp(torch.zeros(3, dtype=torch.float64)).new_tensor([0.48, -0.6, 0.64]) * angle
    phi = phi.expand(1, 3)
    # right: log(exp(phi)^T exp(phi + d)) = J_r d ; left: log(exp(phi + d) exp(phi)^T) = J_l d
    right = _numeric_jacobian(lambda p, d: so3.log(so3.exp(p).transpose(-1, -2) @ so3.exp(p + d)), phi)
    left = _numeric_jacobian(lambda p, d: so3.log(so3.exp(p + d) @ so3.exp(p).transpose(-1, -2)), phi)
    torch.testing.assert_close(se3.so3_right_jacobian(phi), right, atol=1e-8, rtol=0)
    torch.testing.assert_close(se3.so3_left_jacobian(phi), left, atol=1e-8, rtol=0)
    eye = torch.eye(3, dtype=torch.float64).expand(1, 3, 3)
    torch.testing.assert_close(se3.so3_right_jacobian(phi) @ se3.so3_right_jacobian_inverse(phi), eye)
    torch.testing.assert_close(se3.so3_left_jacobian(phi) @ se3.so3_left_jacobian_inverse(phi), eye)
    torch.testing.assert_close(se3.so3_right_jacobian(phi), se3.so3_left_jacobian(phi).transpose(-1, -2))


def test_compose_inverse_apply_agree_with_matrices():
    R1, t1 = se3.se3_exp(_twists(20, 2))
    R2, t2 = se3.se3_exp(_twists(20, 3))
    T1, T2 = se3.se3_to_matrix(R1, t1), se3.se3_to_matrix(R2, t2)
    torch.testing.assert_close(se3.se3_to_matrix(*se3.se3_compose(R1, t1, R2, t2)), T1 @ T2)
    torch.testing.assert_close(se3.se3_to_matrix(*se3.se3_inverse(R1, t1)), torch.linalg.inv(T1))
    p = torch.randn(20, 7, 3, generator=_gen(4), dtype=torch.float64)
    p_h = torch.cat([p, torch.ones(20, 7, 1, dtype=torch.float64)], dim=-1)
    torch.testing.assert_close(se3.se3_apply(R1, t1, p), (p_h @ T1.transpose(-1, -2))[..., :3])
    R, t = se3.se3_from_matrix(T1)
    assert torch.equal(R, R1) and torch.equal(t, t1)
    assert se3.se3_to_matrix(R1[0], t1).shape == (20, 4, 4)  # batch dims broadcast


def test_adjoint_conjugates_twists():
    R, t = se3.se3_exp(_twists(10, 5))
    xi = _twists(10, 6)
    lhs = se3.se3_to_matrix(R, t) @ se3.se3_to_matrix(*se3.se3_exp(xi)) @ torch.linalg.inv(se3.se3_to_matrix(R, t))
    rhs = se3.se3_to_matrix(*se3.se3_exp((se3.se3_adjoint(R, t) @ xi[..., None])[..., 0]))
    torch.testing.assert_close(lhs, rhs)


def test_gradcheck_se3_exp_log():
    xi = torch.cat([_twists(4, 7), _twists(2, 8, angle=1e-6), _twists(2, 9, angle=2.8)]).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: se3.se3_to_matrix(*se3.se3_exp(x)), (xi,))
    R, t = se3.se3_exp(xi.detach())
    R.requires_grad_()
    t.requires_grad_()
    assert torch.autograd.gradcheck(se3.se3_log, (R, t))
    phi = torch.randn(3, 3, generator=_gen(10), dtype=torch.float64, requires_grad=True)
    for fn in (se3.so3_left_jacobian, se3.so3_right_jacobian_inverse):
        assert torch.autograd.gradcheck(fn, (phi,))


def test_float32_round_trip():
    xi = _twists(500, 11).float()
    torch.testing.assert_close(se3.se3_log(*se3.se3_exp(xi)), xi, atol=2e-5, rtol=0)

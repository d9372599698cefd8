"""SO(3) maps against scipy.spatial.transform.Rotation, round trips, near-pi cases, gradchecks."""

import math

import numpy as np
import pytest
import torch
from scipy import stats
from scipy.spatial.transform import Rotation, Slerp

from equigrasp.errors import InvalidInputError
from equigrasp.geometry import so3

DTYPES = [(torch.float32, 2e-6), (torch.float64, 1e-13)]


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def _axes(n, dtype, seed=0):
    a = torch.randn(n, 3, generator=_gen(seed), dtype=torch.float64)
    return (a / a.norm(dim=-1, keepdim=True)).to(dtype)


def test_hat_vee_and_cross_product():
    w, p = torch.randn(2, 10, 3, generator=_gen(), dtype=torch.float64)
    K = so3.hat(w)
    torch.testing.assert_close(K, -K.transpose(-1, -2))
    torch.testing.assert_close((K @ p[..., None])[..., 0], torch.linalg.cross(w, p, dim=-1))
    torch.testing.assert_close(so3.vee(K), w)


@pytest.mark.parametrize("dtype,tol", DTYPES)
def test_exp_log_match_scipy_and_round_trip(dtype, tol):
    R = so3.random_rotation(2000, generator=_gen(1), dtype=dtype)
    w = so3.log(R)
    ref = Rotation.from_matrix(R.double().numpy()).as_rotvec()
    assert np.abs(w.double().numpy() - ref).max() < 20 * tol
    assert (so3.exp(w) - R).abs().max() < 10 * tol
    R_ref = Rotation.from_rotvec(w.double().numpy()).as_matrix()
    assert np.abs(so3.exp(w).double().numpy() - R_ref).max() < 10 * tol


@pytest.mark.parametrize("dtype,tol", DTYPES)
@pytest.mark.parametrize("delta", [0.0, 1e-9, 1e-7, 1e-6, 1e-4, 1e-2, 0.5])
def test_exp_log_near_pi(dtype, tol, delta):
    axis = _axes(500, torch.float64, seed=2)
    R = so3.exp(axis * (math.pi - delta)).to(dtype)
    w = so3.log(R)
    assert (so3.exp(w) - R).abs().max() < 10 * tol
    angle_tol = 10 * tol + (2e-6 if dtype == torch.float32 else 0.0)
    assert (w.norm(dim=-1).double() - (math.pi - delta)).abs().max() < angle_tol


def test_log_of_exact_half_turns():
    axis = _axes(200, torch.float64, seed=3)
    eye = torch.eye(3, dtype=torch.float64)
    R = 2.0 * axis[:, :, None] * axis[:, None, :] - eye  # exactly pi about axis
    w = so3.log(R)
    torch.testing.assert_close(w.norm(dim=-1), torch.full((200,), math.pi, dtype=torch.float64))
    assert (torch.abs((w / math.pi * axis).sum(-1)) - 1).abs().max() < 1e-12  # axis up to sign
    assert (so3.exp(w) - R).abs().max() < 1e-12
    coords = torch.diag_embed(torch.tensor([[1.0, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=torch.float64))
    torch.testing.assert_close(so3.exp(so3.log(coords)), coords, atol=1e-14, rtol=0)


@pytest.mark.parametrize("scale", [0.0, 1e-12, 1e-8, 1e-4, 0.1, 0.49, 0.5, 0.51, 1.0])
def test_log_exp_small_and_across_series_threshold(scale):
    w = _axes(100, torch.float64, seed=4) * scale
    torch.testing.assert_close(so3.log(so3.exp(w)), w, atol=1e-15, rtol=1e-13)


def test_rotation_coefficients_continuous_at_series_threshold():
    below, above = so3.SERIES_THETA2 * (1 - 1e-15), so3.SERIES_THETA2 * (1 + 1e-15)
    for c in so3.rotation_coefficients(torch.tensor([below, above], dtype=torch.float64), "ABCD"):
        assert abs(c[0] - c[1]) < 1e-15  # series (left) and closed form (right) meet
    t2 = torch.tensor([0.3, 1.0, 4.0], dtype=torch.float64)
    A, B, C, D = so3.rotation_coefficients(t2, "ABCD")
    t = t2.sqrt()
    torch.testing.assert_close(A, torch.sin(t) / t)
    torch.testing.assert_close(B, (1 - torch.cos(t)) / t2)
    torch.testing.assert_close(C, (t - torch.sin(t)) / t**3)
    torch.testing.assert_close(D, 1 / t2 - (1 + torch.cos(t)) / (2 * t * torch.sin(t)))


def test_geodesic_distance_vs_scipy_and_tiny_angles():
    R1 = so3.random_rotation(1000, generator=_gen(5), dtype=torch.float64)
    R2 = so3.random_rotation(1000, generator=_gen(6), dtype=torch.float64)
    ref = (Rotation.from_matrix(R1.numpy()).inv() * Rotation.from_matrix(R2.numpy())).magnitude()
    assert np.abs(so3.geodesic_distance(R1, R2).numpy() - ref).max() < 1e-12
    for angle in [1e-9, 1e-7, 1e-4, math.pi - 1e-7]:
        R3 = R1 @ so3.exp(_axes(1000, torch.float64, seed=7) * angle)
        assert (so3.geodesic_distance(R1, R3) / angle - 1).abs().max() < 1e-6
    assert so3.geodesic_distance(R1, R1).abs().max() < 1e-7  # acos(trace) would give ~1e-8


def test_slerp_matches_scipy():
    R1 = so3.random_rotation(50, generator=_gen(8), dtype=torch.float64)
    R2 = so3.random_rotation(50, generator=_gen(9), dtype=torch.float64)
    ts = torch.tensor([0.0, 0.25, 0.5, 1.0], dtype=torch.float64)
    out = so3.slerp(R1[:, None], R2[:, None], ts[None, :])
    for i in range(50):
        ref = Slerp([0, 1], Rotation.from_matrix(np.stack([R1[i].numpy(), R2[i].numpy()])))(ts.numpy()).as_matrix()
        assert np.abs(out[i].numpy() - ref).max() < 1e-12
    d = so3.geodesic_distance(R1, out[:, 2])
    torch.testing.assert_close(d, 0.5 * so3.geodesic_distance(R1, R2))


def test_rot6d_round_trip_and_gram_schmidt():
    R = so3.random_rotation(100, generator=_gen(10), dtype=torch.float64)
    d6 = so3.matrix_to_rot6d(R)
    torch.testing.assert_close(d6[:, :3], R[:, :, 0])
    torch.testing.assert_close(so3.rot6d_to_matrix(d6), R)
    M = so3.rot6d_to_matrix(torch.randn(100, 6, generator=_gen(11), dtype=torch.float64))
    torch.testing.assert_close(M.transpose(-1, -2) @ M, torch.eye(3, dtype=torch.float64).expand(100, 3, 3))
    torch.testing.assert_close(torch.det(M), torch.ones(100, dtype=torch.float64))


@pytest.mark.parametrize("dtype,tol", DTYPES)
def test_quaternion_scalar_first_matches_scipy(dtype, tol):
    R = so3.random_rotation(1000, generator=_gen(12), dtype=dtype)
    near_pi = so3.exp(_axes(200, torch.float64, seed=13) * (math.pi - 1e-7)).to(dtype)
    R = torch.cat([R, near_pi])
    q = so3.matrix_to_quaternion(R)
    ref = Rotation.from_matrix(R.double().numpy()).as_quat(scalar_first=True)
    ref = ref * np.sign(ref[:, :1])
    assert (q[:, 0] >= 0).all()
    assert np.abs(np.abs((q.double().numpy() * ref).sum(-1)) - 1).max() < 10 * tol
    assert (so3.quaternion_to_matrix(q) - R).abs().max() < 10 * tol
    q_ref = torch.tensor(Rotation.from_matrix(R.double().numpy()).as_quat(scalar_first=True), dtype=dtype)
    assert (so3.quaternion_to_matrix(q_ref) - R).abs().max() < 10 * tol


def test_random_rotation_is_haar_and_seeded():
    R = so3.random_rotation(20000, generator=_gen(14), dtype=torch.float64)
    assert torch.equal(R, so3.random_rotation(20000, generator=_gen(14), dtype=torch.float64))
    angle = so3.log(R).norm(dim=-1).numpy()
    assert stats.kstest(angle, lambda w: (w - np.sin(w)) / np.pi).pvalue > 1e-3  # CDF of (1 - cos)/pi
    assert R.mean(0).abs().max() < 0.02
    assert so3.random_rotation((2, 3), generator=_gen(0)).shape == (2, 3, 3, 3)


def test_random_rotation_needs_a_generator_and_draws_on_its_device():
    with pytest.raises(TypeError):
        so3.random_rotation(3)  # generator is a required keyword
    with pytest.raises(InvalidInputError, match="generator"):
        so3.random_rotation(3, generator=None)
    with torch.device("meta"):  # nothing is made on torch's default device
        R = so3.random_rotation(3, generator=_gen(1))
    assert R.device.type == "cpu" and torch.equal(R, so3.random_rotation(3, generator=_gen(1)))


def test_project_to_so3():
    R = so3.random_rotation(100, generator=_gen(15), dtype=torch.float64)
    noisy = R + 1e-3 * torch.randn(100, 3, 3, generator=_gen(16), dtype=torch.float64)
    P = so3.project_to_so3(noisy)
    assert so3.geodesic_distance(P, R).max() < 5e-3
    torch.testing.assert_close(torch.det(P), torch.ones(100, dtype=torch.float64))
    torch.testing.assert_close(so3.project_to_so3(R), R)
    reflection = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))
    assert torch.det(so3.project_to_so3(reflection)) > 0


def test_gradcheck_exp_log_rot6d_distance():
    g = _gen(17)
    w = torch.cat([torch.randn(4, 3, generator=g, dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64),
                   1e-5 * torch.randn(2, 3, generator=g, dtype=torch.float64),
                   0.5 * _axes(2, torch.float64)]).requires_grad_()
    assert torch.autograd.gradcheck(so3.exp, (w,))
    axis = _axes(6, torch.float64, seed=18)
    angles = torch.tensor([1e-6, 0.05, 0.7, 1.5, 2.2, 3.0], dtype=torch.float64)
    R = so3.exp(axis * angles[:, None]).requires_grad_()
    assert torch.autograd.gradcheck(so3.log, (R,))
    d6 = torch.randn(5, 6, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(so3.rot6d_to_matrix, (d6,))
    R2 = so3.random_rotation(5, generator=g, dtype=torch.float64)
    R1 = so3.random_rotation(5, generator=g, dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(lambda a: so3.geodesic_distance(a, R2), (R1,))
    q = torch.randn(5, 4, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(so3.quaternion_to_matrix, (q,))


def test_zero_rotation_gradients_are_finite():
    w = torch.zeros(3, 3, dtype=torch.float64, requires_grad=True)
    so3.log(so3.exp(w)).sum().backward()
    torch.testing.assert_close(w.grad, torch.ones_like(w))
    R = torch.eye(3, dtype=torch.float64).requires_grad_()
    so3.geodesic_distance(R, torch.eye(3, dtype=torch.float64)).backward()
    assert torch.isfinite(R.grad).all()


def test_bad_shapes_raise():
    with pytest.raises(InvalidInputError, match=r"\(\.\.\., 3\)"):
        so3.exp(torch.zeros(4, 2))
    with pytest.raises(InvalidInputError, match="float"):
        so3.log(torch.zeros(3, 3, dtype=torch.long))
    with pytest.raises(InvalidInputError):
        so3.rot6d_to_matrix(torch.zeros(5))

"""Force closure (DexGraspNet E_fc), friction-cone projection and wrench residual (EquiDexFlow)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.physics import (
    contact_wrenches,
    decompose_force,
    force_closure_energy,
    friction_cone_violation,
    grasp_matrix,
    gravity_wrench,
    net_wrench,
    project_friction_cone,
    soft_cone_map,
    violates_friction_cone,
    wrench_residual,
)

F64 = torch.float64


def unit(x):
    return torch.nn.functional.normalize(x, dim=-1)


# ------------------------------------------------------------------ force closure


def test_grasp_matrix_is_dexgraspnet_g_transposed():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 4, 3, generator=g, dtype=F64)
    # DexGraspNet energy.py: g = [I, x @ T] with this 3 x 9 matrix, shape (B, 3M, 6)
    T = torch.tensor([[0, 0, 0, 0, 0, -1, 0, 1, 0],
                      [0, 0, 1, 0, 0, 0, -1, 0, 0],
                      [0, -1, 0, 1, 0, 0, 0, 0, 0]], dtype=F64)
    eye = torch.eye(3, dtype=F64).expand(3, 4, 3, 3).reshape(3, 12, 3)
    g_dgn = torch.cat([eye, (x @ T).view(3, 12, 3)], dim=2)
    # its rows [I, [x]_x] give the torque n x x: our G (torque x x f) with the torque rows negated
    flip = torch.tensor([1.0, 1, 1, -1, -1, -1], dtype=F64)
    assert torch.allclose(grasp_matrix(x).transpose(1, 2) * flip, g_dgn, atol=0)
    n = unit(torch.randn(3, 4, 3, generator=g, dtype=F64))
    e_dgn = torch.linalg.norm(n.reshape(3, 1, 12) @ g_dgn, dim=(1, 2)) ** 2
    assert torch.allclose(force_closure_energy(x, n), e_dgn, atol=1e-12)
    # = |sum n|^2 + |sum x x n|^2, and the centre shifts the contacts
    explicit = n.sum(1).pow(2).sum(-1) + torch.cross(x, n, dim=-1).sum(1).pow(2).sum(-1)
    assert torch.allclose(force_closure_energy(x, n), explicit, atol=1e-12)
    c = torch.tensor([0.1, -0.2, 0.3], dtype=F64)
    assert torch.allclose(force_closure_energy(x, n, center=c), force_closure_energy(x - c, n), atol=1e-12)


def test_force_closure_zero_for_symmetric_sphere_contacts_positive_for_one_sided():
    r = 0.04
    antipodal = torch.tensor([[1.0, 0, 0], [-1.0, 0, 0]], dtype=F64)
    tetra = unit(torch.tensor([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=F64))
    for dirs in (antipodal, tetra):
        x = r * dirs[None]
        assert float(force_closure_energy(x, -dirs[None])) < 1e-28  # inward normals
        assert float(force_closure_energy(x, dirs[None])) < 1e-28  # outward: same energy
    one_sided = unit(torch.tensor([[1.0, 0.3, 0], [1.0, -0.3, 0.2], [1.0, 0, -0.4], [0.8, 0.1, 0.5]], dtype=F64))
    assert float(force_closure_energy(r * one_sided[None], -one_sided[None])) > 10.0  # |sum n|^2 of near-parallel
    x = (r * one_sided[None]).requires_grad_()
    n = unit(torch.randn(1, 4, 3, generator=torch.Generator().manual_seed(1), dtype=F64))
    assert torch.autograd.gradcheck(lambda p: force_closure_energy(p, n), (x,))
    assert torch.autograd.gradcheck(lambda v: force_closure_energy(x.detach(), v), (n.clone().requires_grad_(),))


# ------------------------------------------------------------------ friction cone


def brute_force_projection(f, n, mu, angles=20000):
    """Nearest cone point by dense search over the boundary rays (each ray's best length in closed
    form, the apex included as length 0), refined on a 2000x finer grid around the best angle."""
    a = np.asarray(n, dtype=np.float64)
    t1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(a, t1)
    if np.linalg.norm(f - (f @ a) * a) <= mu * (f @ a):
        return f.copy()

    def best_on(th):
        rays = a[None] + mu * (np.cos(th)[:, None] * t1 + np.sin(th)[:, None] * t2)
        cand = np.clip(rays @ f / (rays * rays).sum(1), 0, None)[:, None] * rays
        k = np.argmin(((cand - f) ** 2).sum(1))
        return th[k], cand[k]

    step = 2 * np.pi / angles
    th, _ = best_on(np.arange(angles) * step)
    return best_on(th + np.linspace(-step, step, 2001))[1]


def random_forces(seed=0, shape=(64,)):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, 3, generator=g, dtype=F64), unit(torch.randn(*shape, 3, generator=g, dtype=F64))


@pytest.mark.parametrize("mu", [0.0, 0.3, 1.0, 2.5])
def test_cone_projection_properties(mu):
    f, n = random_forces(1, (5, 40))
    p = project_friction_cone(f, n, mu)
    f_n, f_t = decompose_force(p, n)
    assert torch.all(f_t.norm(dim=-1) <= mu * f_n + 1e-12)  # in the cone
    assert torch.allclose(project_friction_cone(p, n, mu), p, atol=1e-12)  # idempotent
    inside = ~violates_friction_cone(f, n, mu, tolerance=0.0)
    assert torch.equal(p[inside], f[inside])  # points already inside stay
    residual = f - p  # Moreau: the residual is orthogonal to the projection and lies in the polar cone
    assert torch.allclose((residual * p).sum(-1), torch.zeros(5, 40, dtype=F64), atol=1e-12)
    r_n, r_t = decompose_force(residual, n)
    polar_ok = (mu * r_t.norm(dim=-1) <= -r_n + 1e-12) if mu > 0 else (r_n <= 1e-12)
    assert torch.all(polar_ok)
    if mu == 0.0:
        assert torch.allclose(p, (f * n).sum(-1, keepdim=True).clamp_min(0) * n, atol=1e-15)


@pytest.mark.parametrize("mu", [0.2, 0.5, 1.5])
def test_cone_projection_matches_brute_force(mu):
    f, n = random_forces(2, (12,))
    f = torch.cat([f, -n[:3] + 0.01 * f[:3]])  # include points in the polar cone
    n = torch.cat([n, n[:3]])
    p = project_friction_cone(f, n, mu)
    for i in range(len(f)):
        ref = brute_force_projection(f[i].numpy(), n[i].numpy(), mu)
        assert np.linalg.norm(p[i].numpy() - f[i].numpy()) <= np.linalg.norm(ref - f[i].numpy()) + 1e-10
        np.testing.assert_allclose(p[i].numpy(), ref, atol=2e-6)


def test_cone_projection_and_soft_map_gradients():
    f, n = random_forces(3, (6,))
    x = f.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda v: project_friction_cone(v, n, 0.5), (x,))
    assert torch.autograd.gradcheck(lambda v: soft_cone_map(v, n, 0.5), (x,))
    y = n.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda v: project_friction_cone(f, v, 0.5), (y,))
    zero = torch.zeros(2, 3, dtype=F64, requires_grad=True)  # no NaN at the apex
    project_friction_cone(zero, n[:2], 0.5).sum().backward()
    assert torch.isfinite(zero.grad).all()


def test_soft_cone_map_matches_equidexflow_formula_and_stays_in_cone():
    f, n = random_forces(4, (50,))
    out = soft_cone_map(f, n, 0.5)
    for i in range(50):
        phi = float(f[i] @ n[i])
        fn = math.log1p(math.exp(phi))
        ft = f[i] - phi * n[i]
        s = min(1.0, 0.5 * fn / max(float(ft.norm()), 1e-8))
        assert torch.allclose(out[i], fn * n[i] + s * ft, atol=1e-12)
    f_n, f_t = decompose_force(out, n)
    assert torch.all(f_n > 0) and torch.all(f_t.norm(dim=-1) <= 0.5 * f_n + 1e-12)
    assert not violates_friction_cone(out, n, 0.5).any()
    assert torch.all(friction_cone_violation(out, n, 0.5) <= 1e-12)


def test_friction_violation_values():
    n = torch.tensor([[0.0, 0, 1]], dtype=F64).expand(3, 3)
    f = torch.tensor([[0.2, 0, 1], [2.0, 0, 1], [0, 0, -1]], dtype=F64)
    v = friction_cone_violation(f, n, 0.5)
    assert torch.allclose(v, torch.tensor([0.0, 1.5, 1.5], dtype=F64))  # pulling: 0.5 (cone) + 1 (sign)
    assert violates_friction_cone(f, n, 0.5).tolist() == [False, True, True]
    with pytest.raises(InvalidInputError, match="mu"):
        project_friction_cone(f, n, -0.1)
    with pytest.raises(InvalidInputError, match="same shape"):
        project_friction_cone(f, n[:2], 0.5)


# ------------------------------------------------------------------ wrench residual


def test_wrench_residual_zero_for_a_balanced_pinch_against_gravity():
    m, r, squeeze = 0.2, 0.03, 3.0
    weight = m * 9.81
    x = torch.tensor([[[r, 0, 0], [-r, 0, 0]]], dtype=F64)
    f = torch.tensor([[[-squeeze, 0, weight / 2], [squeeze, 0, weight / 2]]], dtype=F64)
    g = gravity_wrench(m, dtype=F64)
    assert torch.allclose(g, torch.tensor([0, 0, -weight, 0, 0, 0], dtype=F64))
    assert float(wrench_residual(x, f, g)) < 1e-14
    assert not violates_friction_cone(f, unit(-x), 0.5).any()  # and it is a frictional grasp
    # the net wrench is the grasp matrix times the stacked forces
    assert torch.allclose(net_wrench(x, f), (grasp_matrix(x) @ f.reshape(1, 6, 1))[..., 0], atol=1e-15)
    # drop one finger: the residual is the missing finger's wrench
    mask = torch.tensor([[True, False]])
    missing = contact_wrenches(x, f)[0, 1]
    assert float(wrench_residual(x, f, g, mask=mask)) == pytest.approx(float(missing.norm()), abs=1e-14)
    # torque scaling divides every torque, the external one too
    off = torch.tensor([0.0, 0.0, 0.05], dtype=F64)
    ext = torch.tensor([0, 0, 0, 0.3, 0, 0], dtype=F64)
    raw = net_wrench(x, f, center=off) + ext
    scaled = wrench_residual(x, f, ext, center=off, torque_length=0.1)
    expected = torch.cat([raw[0, :3], raw[0, 3:] / 0.1]).norm()
    assert float(scaled) == pytest.approx(float(expected), abs=1e-12)


def test_wrench_residual_gradient_and_bad_inputs():
    g = torch.Generator().manual_seed(5)
    x = torch.randn(2, 4, 3, generator=g, dtype=F64).requires_grad_()
    f = torch.randn(2, 4, 3, generator=g, dtype=F64).requires_grad_()
    w = torch.randn(2, 6, generator=g, dtype=F64)
    assert torch.autograd.gradcheck(lambda a, b: wrench_residual(a, b, w, torque_length=0.2), (x, f))
    with pytest.raises(InvalidInputError, match="external_wrench"):
        wrench_residual(x, f, torch.zeros(5, dtype=F64))
    with pytest.raises(InvalidInputError, match="mask"):
        net_wrench(x, f, mask=torch.ones(2, 3, dtype=torch.bool))
    with pytest.raises(InvalidInputError, match="torque_length"):
        wrench_residual(x, f, torque_length=0.0)

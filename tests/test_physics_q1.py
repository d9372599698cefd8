"""Q1 epsilon metric: known configurations, support-function brute force, rotation and scale behaviour."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.optimize import linprog
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from equigrasp.errors import InvalidInputError
from equigrasp.physics import grasp_wrench_points, q1_epsilon

AXES = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
TETRA = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)


def on_sphere(dirs, r=0.04):
    """Contacts on a sphere of radius r about the origin, inward normals."""
    return (r * dirs)[None], (-dirs)[None]


def test_known_configurations():
    assert q1_epsilon(*on_sphere(AXES), 0.5)[0] > 0.05  # six frictional contacts
    assert q1_epsilon(*on_sphere(TETRA), 0.5)[0] > 0.01  # four frictional contacts
    assert q1_epsilon(*on_sphere(AXES[:2]), 0.0)[0] == 0.0  # two frictionless contacts
    assert q1_epsilon(*on_sphere(AXES[:2]), 1.0)[0] == 0.0  # two frictional: no torque about their axis
    assert q1_epsilon(*on_sphere(AXES), 0.0)[0] == 0.0  # frictionless on a sphere: no torque at all
    one_sided = AXES[[0, 2, 3, 4, 5]] + np.array([1.5, 0, 0])  # all normals have -x components
    one_sided /= np.linalg.norm(one_sided, axis=1, keepdims=True)
    assert q1_epsilon(0.04 * one_sided[None], -one_sided[None], 0.3)[0] == 0.0
    # a cube held by 12 frictionless contacts (two per face, off centre): form closure
    x, n = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            for offset in (-0.5, 0.5):
                p = np.zeros(3)
                p[axis], p[(axis + 1) % 3] = sign, offset * sign
                x.append(0.02 * p)
                n.append(-sign * np.eye(3)[axis])
    assert q1_epsilon(np.array(x)[None], np.array(n)[None], 0.0)[0] > 0.01
    # Q1 grows with friction
    values = [q1_epsilon(*on_sphere(TETRA), mu)[0] for mu in (0.2, 0.5, 1.0)]
    assert values[0] < values[1] < values[2]


def test_q1_is_the_minimum_of_the_wrench_support_function():
    """Q1 = min over unit u of max_j u . w_j (the inner radius of the hull), by brute force."""
    x, n = on_sphere(TETRA)
    mu, k = 0.5, 8
    q1 = q1_epsilon(x, n, mu, num_edges=k)[0]
    L = float(np.linalg.norm(x[0], axis=1).max())
    w = grasp_wrench_points(x[0], n[0], mu, k, np.zeros(3), L)
    rng = np.random.default_rng(0)
    u = rng.standard_normal((200000, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    support = (u @ w.T).max(axis=1)
    assert support.min() >= q1 - 1e-12  # the ball of radius Q1 is inside the hull
    # and the boundary is reached at distance Q1: shoot a ray along the nearest facet's normal and
    # find where it leaves conv(w) by linear programming (max t : t u = sum l_j w_j, sum l = 1, l >= 0)
    facets = ConvexHull(w).equations
    u_star = facets[np.argmax(facets[:, -1]), :6]
    K = len(w)
    A_eq = np.zeros((7, K + 1))
    A_eq[:6, :K], A_eq[:6, K], A_eq[6, :K] = w.T, -u_star, 1.0
    lp = linprog(np.r_[np.zeros(K), -1.0], A_eq=A_eq, b_eq=np.r_[np.zeros(6), 1.0],
                 bounds=[(0, None)] * K + [(None, None)], method="highs")
    assert lp.success and -lp.fun == pytest.approx(q1, rel=1e-9)


def test_q1_invariant_to_rotating_contacts_normals_and_centre():
    rng = np.random.default_rng(1)
    dirs = rng.standard_normal((5, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs[:, 0] = np.abs(dirs[:, 0]) * np.sign(np.arange(5) - 1.5)  # spread over both sides
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    x, n = on_sphere(dirs)
    c = np.array([0.003, -0.002, 0.001])
    base = q1_epsilon(x, n, 0.5, center=c)[0]
    assert base > 0
    for R in Rotation.random(5, random_state=2).as_matrix():
        rotated = q1_epsilon(x @ R.T, n @ R.T, 0.5, center=R @ c)[0]
        assert rotated == pytest.approx(base, rel=1e-9, abs=1e-12)
    # batched = one by one; torch inputs work too
    batch = q1_epsilon(torch.as_tensor(np.concatenate([x, x])), np.concatenate([n, -n * 1.0]), 0.5, center=c)
    assert batch[0] == pytest.approx(base, rel=1e-12)
    assert batch[1] == pytest.approx(base, rel=1e-9)  # all normals flipped: the mirrored hull (k even)


def test_q1_scaling_as_documented():
    x, n = on_sphere(TETRA, r=0.05)
    base = q1_epsilon(x, n, 0.6)[0]  # default L: the largest contact distance from the centre
    assert q1_epsilon(3.0 * x, n, 0.6)[0] == pytest.approx(base, rel=1e-9)  # scale-invariant
    L = 0.08
    fixed = q1_epsilon(x, n, 0.6, torque_length=L)[0]
    assert q1_epsilon(2.0 * x, n, 0.6, torque_length=2.0 * L)[0] == pytest.approx(fixed, rel=1e-9)
    assert q1_epsilon(x / L, n, 0.6, torque_length=1.0)[0] == pytest.approx(fixed, rel=1e-9)
    assert fixed != pytest.approx(base, rel=1e-3)  # the torque scale matters
    assert q1_epsilon(x, n, 0.6, num_edges=16)[0] > base  # finer cones are larger polytopes


def test_bad_inputs():
    x, n = on_sphere(TETRA)
    with pytest.raises(InvalidInputError, match="contacts"):
        q1_epsilon(x[0], n[0], 0.5)
    with pytest.raises(InvalidInputError, match="num_edges"):
        q1_epsilon(x, n, 0.5, num_edges=2)
    with pytest.raises(InvalidInputError, match="mu"):
        q1_epsilon(x, n, -1.0)
    with pytest.raises(InvalidInputError, match="torque_length"):
        q1_epsilon(np.zeros((1, 3, 3)), n[:, :3], 0.5)

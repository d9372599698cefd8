"""Point clouds: FPS (vs fpsample and random subsets), kNN vs brute force, normals vs analytic shapes."""

import math

import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry import estimate_normals, farthest_point_sampling, knn


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def _sphere(n, radius, seed=0):
    x = torch.randn(n, 3, generator=_gen(seed), dtype=torch.float64)
    return x / x.norm(dim=-1, keepdim=True) * radius


def _box_surface(n, half, seed=0):
    """Uniform points on the surface of a box with half extents ``half``, and their face normals."""
    g = np.random.default_rng(seed)
    areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]]).repeat(2)
    face = g.choice(6, size=n, p=areas / areas.sum())
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    p = g.uniform(-1, 1, size=(n, 3)) * half
    p[np.arange(n), axis] = sign * half[axis]
    normal = np.zeros((n, 3))
    normal[np.arange(n), axis] = sign
    return torch.tensor(p), torch.tensor(normal)


def _covering(points, idx):
    """Largest distance from any point to its nearest chosen sample."""
    return torch.cdist(points, points[idx]).min(dim=1).values.max()


def test_fps_distinct_deterministic_and_covers_better_than_random():
    P = torch.rand(3, 2000, 3, generator=_gen(1), dtype=torch.float64)
    idx = farthest_point_sampling(P, 256)
    assert idx.shape == (3, 256) and (idx[:, 0] == 0).all()
    assert all(len(set(row.tolist())) == 256 for row in idx)
    assert torch.equal(idx, farthest_point_sampling(P, 256))
    rand = torch.randperm(2000, generator=_gen(2))[:256]
    for b in range(3):
        assert _covering(P[b], idx[b]) < 0.7 * _covering(P[b], rand)
    seeded = farthest_point_sampling(P, 16, generator=_gen(3))
    assert torch.equal(seeded, farthest_point_sampling(P, 16, generator=_gen(3)))
    assert farthest_point_sampling(P[0], 5).shape == (5,)
    with torch.device("meta"):  # the random start follows the generator / points, not the default device
        on_cpu = farthest_point_sampling(P, 16, generator=_gen(3))
    assert torch.equal(on_cpu, seeded)


def test_fps_matches_fpsample_reference():
    fpsample = pytest.importorskip("fpsample")
    P = np.random.default_rng(4).random((3000, 3))
    ref = np.asarray(fpsample.fps_sampling(P, 200, start_idx=0))
    assert np.array_equal(farthest_point_sampling(torch.tensor(P), 200).numpy(), ref)


def test_fps_farthest_start_is_the_swapped_start_and_order_free():
    P = torch.rand(3, 500, 3, generator=_gen(5), dtype=torch.float64)
    P[:, 7] = P[:, 0] + 0.0  # a duplicate of point 0: ties with it break as after the swap
    idx = farthest_point_sampling(P, 32, start="farthest")
    start = (P - P.mean(1, keepdim=True)).square().sum(-1).argmax(-1)
    assert torch.equal(idx[:, 0], start)
    perm = torch.arange(500).repeat(3, 1)  # the reference: swap the start with point 0, FPS from index 0
    perm[torch.arange(3), start] = 0
    perm[:, 0] = start
    swapped = torch.gather(P, 1, perm[..., None].expand(-1, -1, 3))
    assert torch.equal(idx, perm.gather(1, farthest_point_sampling(swapped, 32)))
    assert torch.equal(farthest_point_sampling(P[0], 32, start="farthest"), idx[0])
    Q = P[:, 1:]  # no ties: the samples do not depend on the points' order
    shuffle = torch.randperm(499, generator=_gen(6))
    again = shuffle[farthest_point_sampling(Q[:, shuffle], 32, start="farthest")]
    assert torch.equal(again, farthest_point_sampling(Q, 32, start="farthest"))


def test_knn_matches_brute_force():
    q = torch.rand(2, 300, 3, generator=_gen(5), dtype=torch.float64)
    p = torch.rand(2, 500, 3, generator=_gen(6), dtype=torch.float64)
    dist, idx = knn(q, p, 7)
    brute = ((q[:, :, None] - p[:, None]) ** 2).sum(-1).sqrt()
    ref_dist, ref_idx = brute.sort(dim=-1)
    torch.testing.assert_close(dist, ref_dist[..., :7], atol=1e-15, rtol=0)
    assert torch.equal(idx, ref_idx[..., :7])
    d0, i0 = knn(q[0], p[0], 3)
    assert torch.equal(i0, idx[0, :, :3])
    q.requires_grad_()
    assert torch.autograd.gradcheck(lambda x: knn(x, p, 3)[0], (q[:, :5],))


def test_sphere_normals_match_analytic():
    x = _sphere(3000, 0.05)
    n = estimate_normals(x, k=16)
    cos = (n * x / 0.05).sum(-1)
    assert cos.min() > 0.99  # right direction AND outward sign everywhere
    torch.testing.assert_close(n.norm(dim=-1), torch.ones(3000, dtype=torch.float64))


def test_box_normals_match_faces_away_from_edges():
    half = np.array([0.05, 0.03, 0.02])
    p, normal = _box_surface(8000, half)
    n = estimate_normals(p.float(), k=16)
    on_face_axis = normal.abs().argmax(-1)
    tangential = p.abs() - torch.tensor(half)
    tangential[torch.arange(len(p)), on_face_axis] = -1.0
    interior = tangential.max(-1).values < -0.008  # 8 mm from every edge
    cos = (n.double() * normal).sum(-1)[interior]
    assert interior.sum() > 3000 and cos.min() > 0.999


def test_torus_normals_are_consistent_on_a_nonconvex_surface():
    g = _gen(7)
    u, v = torch.rand(2, 6000, generator=g, dtype=torch.float64) * 2 * math.pi
    R, r = 0.1, 0.03
    p = torch.stack([(R + r * v.cos()) * u.cos(), (R + r * v.cos()) * u.sin(), r * v.sin()], -1)
    normal = torch.stack([v.cos() * u.cos(), v.cos() * u.sin(), v.sin()], -1)
    cos = (estimate_normals(p, k=16) * normal).sum(-1)
    assert cos.min() > 0.95  # the inner ring faces the centroid yet is oriented correctly


def test_viewpoint_orientation_and_batching():
    x = _sphere(2000, 0.05, seed=8)
    camera = torch.tensor([0.0, 0.0, 0.5], dtype=torch.float64)
    visible = x[x[:, 2] > 0.01]  # the cap a camera above would see
    n = estimate_normals(visible, k=16, orient="viewpoint", viewpoint=camera)
    assert ((camera - visible) * n).sum(-1).min() > 0
    assert (n * visible / 0.05).sum(-1).min() > 0.98  # one-sided neighbourhoods at the rim tilt a little
    batch = torch.stack([x, 2 * x])
    nb = estimate_normals(batch, k=16)
    assert nb.shape == (2, 2000, 3)
    torch.testing.assert_close(nb[0], nb[1])
    raw = estimate_normals(x, k=16, orient="none")
    assert (raw * x / 0.05).sum(-1).abs().min() > 0.99


def test_invalid_arguments_raise():
    x = torch.rand(50, 3, generator=_gen(20))
    with pytest.raises(InvalidInputError, match="orient"):
        estimate_normals(x, orient="inward")
    with pytest.raises(InvalidInputError, match="viewpoint"):
        estimate_normals(x, orient="viewpoint")
    with pytest.raises(InvalidInputError, match="k must be"):
        farthest_point_sampling(x, 51)
    with pytest.raises(InvalidInputError, match="first, random, farthest"):
        farthest_point_sampling(x, 5, start="centroid")
    with pytest.raises(InvalidInputError, match="generator"):
        farthest_point_sampling(x, 5, start="random")
    with pytest.raises(InvalidInputError, match="generator"):
        farthest_point_sampling(x, 5, generator=_gen(22), start="farthest")
    with pytest.raises(InvalidInputError, match=r"\(N, 3\)"):
        knn(torch.rand(2, 2, 2, 3, generator=_gen(21)), x, 2)

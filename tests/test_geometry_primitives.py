"""Primitive SDFs: sign, distance to dense surface samples, MuJoCo's own distances, gradients."""

import math

import mujoco
import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError, UnknownNameError
from equigrasp.geometry import knn, points_to_frame, primitive_sdf, random_rotation, sdf_box, sdf_ellipsoid

F64 = torch.float64
SIZES = {  # MuJoCo size attributes
    "sphere": [0.03, 0.0, 0.0],
    "capsule": [0.015, 0.03, 0.0],
    "cylinder": [0.02, 0.03, 0.0],
    "box": [0.03, 0.02, 0.015],
    "ellipsoid": [0.04, 0.025, 0.015],
}
H = 4e-4  # surface sample spacing (m)


def _fibonacci(n):
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


def _n_sphere(radius):
    return int(4 * math.pi * radius**2 / H**2) + 1


def _grid(a, b, step):
    u = np.arange(-a, a + step / 2, step)
    v = np.arange(-b, b + step / 2, step)
    return np.stack(np.meshgrid(u, v, indexing="ij"), -1).reshape(-1, 2)


def _disk(radius):
    xy = _grid(radius, radius, H)
    xy = xy[np.linalg.norm(xy, axis=1) <= radius]
    ring = np.linspace(0, 2 * math.pi, int(2 * math.pi * radius / H) + 1)
    return np.concatenate([xy, radius * np.stack([np.cos(ring), np.sin(ring)], -1)])


def _tube(radius, half):
    a = np.linspace(0, 2 * math.pi, int(2 * math.pi * radius / H) + 1)
    z = np.arange(-half, half + H / 2, H)
    A, Z = np.meshgrid(a, z, indexing="ij")
    return np.stack([radius * np.cos(A), radius * np.sin(A), Z], -1).reshape(-1, 3)


def surface_samples(kind, size):
    """Dense points (spacing ~0.4 mm) on the primitive's surface, local frame."""
    r, h = size[0], size[1]
    if kind == "sphere":
        return r * _fibonacci(_n_sphere(r))
    if kind == "ellipsoid":
        return np.array(size) * _fibonacci(_n_sphere(max(size)))
    if kind == "capsule":
        ball = r * _fibonacci(_n_sphere(r))
        ball[:, 2] += np.where(ball[:, 2] > 0, h, -h)
        return np.concatenate([ball, _tube(r, h)])
    if kind == "cylinder":
        cap = _disk(r)
        caps = [np.concatenate([cap, np.full((len(cap), 1), s * h)], 1) for s in (-1, 1)]
        return np.concatenate([_tube(r, h), *caps])
    faces = []
    for axis in range(3):
        others = [i for i in range(3) if i != axis]
        uv = _grid(size[others[0]], size[others[1]], H)
        for s in (-1, 1):
            p = np.zeros((len(uv), 3))
            p[:, others], p[:, axis] = uv, s * size[axis]
            faces.append(p)
    return np.concatenate(faces)


def _inside(kind, size, p):
    r, h = size[0], size[1]
    if kind == "sphere":
        return np.linalg.norm(p, axis=1) < r
    if kind == "capsule":
        return np.linalg.norm(p - np.stack([0 * p[:, 0], 0 * p[:, 0], np.clip(p[:, 2], -h, h)], 1), axis=1) < r
    if kind == "cylinder":
        return (np.linalg.norm(p[:, :2], axis=1) < r) & (np.abs(p[:, 2]) < h)
    if kind == "box":
        return np.all(np.abs(p) < np.array(size), axis=1)
    return ((p / np.array(size)) ** 2).sum(1) < 1


def _queries(n, seed):
    return np.random.default_rng(seed).normal(size=(n, 3)) * 0.035


@pytest.mark.parametrize("kind", list(SIZES))
def test_sign_and_distance_to_dense_surface(kind):
    size = SIZES[kind]
    p = _queries(600, 1)
    sdf = primitive_sdf(kind, torch.tensor(size, dtype=F64), torch.tensor(p)).numpy()
    assert np.array_equal(sdf < 0, _inside(kind, size, p))
    surface = torch.tensor(surface_samples(kind, size))
    sampled = knn(torch.tensor(p), surface, 1)[0][:, 0].numpy()
    # sampled distance >= true distance and exceeds it by at most ~H^2 / (4 d)
    assert np.all(sampled >= np.abs(sdf) - 1e-12)
    far = np.abs(sdf) > 0.008  # H^2 / (4 d^2) < 6e-4 there
    outside = far & (sdf > 0)
    assert outside.sum() > 100
    assert np.max((sampled - np.abs(sdf))[outside] / np.abs(sdf)[outside]) < 1e-3
    assert np.max((sampled - np.abs(sdf))[far & (sdf < 0)], initial=0.0) < 2e-5


@pytest.mark.parametrize("kind", list(SIZES))
def test_matches_mujoco_geom_distance(kind):
    size = SIZES[kind]
    xml = f"""<mujoco><worldbody><geom type="{kind}" size="{' '.join(str(s) for s in size if s)}"/>
      <body mocap="true"><geom type="sphere" size="1e-4" contype="0" conaffinity="0"/></body>
      </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    p = _queries(60, 2)
    ref = []
    for point in p:
        data.mocap_pos[0] = point
        mujoco.mj_forward(model, data)
        ref.append(mujoco.mj_geomDistance(model, data, 0, 1, 1.0, np.zeros(6)) + 1e-4)
    ours = primitive_sdf(kind, torch.tensor(size, dtype=F64), torch.tensor(p)).numpy()
    tol = 2e-6 if kind == "ellipsoid" else 1e-12  # MuJoCo solves the ellipsoid iteratively
    assert np.abs(ours - np.array(ref)).max() < tol


@pytest.mark.parametrize("kind", list(SIZES))
def test_gradients_match_finite_differences_and_are_unit(kind):
    size = torch.tensor(SIZES[kind], dtype=F64)
    p = torch.tensor(_queries(40, 3)).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: primitive_sdf(kind, size, x), (p,))
    (grad,) = torch.autograd.grad(primitive_sdf(kind, size, p).sum(), p)
    norm = grad.norm(dim=-1)
    assert ((norm - 1).abs() < 1e-9).float().mean() > 0.95  # |grad| = 1 except on the medial axis


def test_batched_parameters_frames_and_float32():
    g = torch.Generator().manual_seed(4)
    R = random_rotation(5, generator=g, dtype=F64)
    t = torch.randn(5, 3, generator=g, dtype=F64) * 0.1
    half = torch.rand(5, 3, generator=g, dtype=F64) * 0.03 + 0.01
    p_local = torch.randn(5, 50, 3, generator=g, dtype=F64) * 0.03
    p_world = p_local @ R.transpose(-1, -2) + t[:, None]
    torch.testing.assert_close(points_to_frame(p_world, R, t), p_local)
    batched = sdf_box(points_to_frame(p_world, R, t), half)
    assert batched.shape == (5, 50)
    for b in range(5):
        torch.testing.assert_close(batched[b], sdf_box(p_local[b], half[b]))
    radii = torch.tensor([0.04, 0.025, 0.015])
    torch.testing.assert_close(sdf_ellipsoid(p_local.float(), radii), sdf_ellipsoid(p_local, radii.double()).float())
    assert sdf_ellipsoid(p_local.float(), radii).dtype == torch.float32


def test_ellipsoid_degenerate_inside_points():
    """Inside points on principal planes, where the closest-point equation has no interior root."""
    size = SIZES["ellipsoid"]
    p = torch.tensor([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.03, 0.01, 0.0], [0.0, 0.0, 0.005]], dtype=F64)
    sampled = knn(p, torch.tensor(surface_samples("ellipsoid", size)), 1)[0][:, 0]
    sdf = sdf_ellipsoid(p, torch.tensor(size, dtype=F64))
    assert (sdf < 0).all()
    assert ((sampled - sdf.abs()) >= -1e-12).all() and ((sampled - sdf.abs()) < 2e-5).all()
    spheroid = torch.tensor([0.02, 0.02, 0.05], dtype=F64)
    torch.testing.assert_close(sdf_ellipsoid(torch.zeros(1, 3, dtype=F64), spheroid), torch.tensor([-0.02], dtype=F64))


def test_bad_inputs_raise():
    with pytest.raises(UnknownNameError, match="capsule"):
        primitive_sdf("cone", torch.ones(3), torch.zeros(4, 3))
    with pytest.raises(InvalidInputError, match="radius"):
        primitive_sdf("sphere", torch.tensor([-1.0, 0, 0]), torch.zeros(4, 3))

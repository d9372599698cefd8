"""Surface points, contact candidates, collision primitives and the hand signed distance."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from equigrasp.geometry.primitives import primitive_sdf
from equigrasp.hands import HandModel, get_hand, get_spec, hand_names
from equigrasp.hands.collision import fit_primitive, primitive_mesh
from test_hands_kinematics import random_grasps


def _inside_points(kind: str, size: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Points strictly inside a primitive (its own frame), built from its definition."""
    r, h = size[0], size[1]
    ball = rng.normal(size=(n, 3))
    ball *= (rng.uniform(size=(n, 1)) ** (1 / 3)) * 0.95 / np.linalg.norm(ball, axis=1, keepdims=True)
    if kind == "sphere":
        return r * ball
    if kind == "capsule":
        return r * ball + np.stack([np.zeros(n), np.zeros(n), rng.uniform(-h, h, n)], axis=1)
    if kind == "box":
        return rng.uniform(-0.95, 0.95, (n, 3)) * size
    if kind == "cylinder":
        disc = r * 0.95 * np.sqrt(rng.uniform(size=n))
        angle = rng.uniform(0, 2 * np.pi, n)
        return np.stack([disc * np.cos(angle), disc * np.sin(angle), rng.uniform(-0.95, 0.95, n) * h], axis=1)
    return ball * size  # ellipsoid


@pytest.mark.parametrize("name", hand_names())
def test_points_have_fixed_counts_and_unit_normals(name):
    hand = get_hand(name)
    rotation, translation, joints = random_grasps(hand, 3, seed=10)
    pose = hand.pose(rotation, translation, joints)
    surface, normals = pose.surface_points(), pose.surface_normals()
    contacts, contact_normals = pose.contact_candidates()
    assert surface.shape == normals.shape == (3, hand.surface_link_index.numel(), 3)
    assert contacts.shape == contact_normals.shape == (3, hand.contact_link_index.numel(), 3)
    assert hand.surface_link_index.numel() >= hand.spec.surface_points - 32
    for n in (normals, contact_normals):
        assert float((n.norm(dim=-1) - 1).abs().max()) < 1e-6  # link offsets are float32 in the chain
    contact_links = {hand.link_names[int(i)] for i in hand.contact_link_index}
    assert contact_links == {c.link for c in hand.spec.contact_links}
    # the visual surface hugs the collision geometry: few points far outside it
    outside = pose.signed_distance(surface)
    assert float(torch.quantile(outside.flatten(), 0.9)) < 0.003


def test_surface_sampling_is_deterministic():
    fresh = HandModel(get_spec("shadow"))
    cached = get_hand("shadow")
    assert np.array_equal(fresh.surface.points, cached.surface.points)
    assert np.array_equal(fresh.contacts.points, cached.contacts.points)


@pytest.mark.parametrize("name", hand_names())
def test_signed_distance_is_negative_inside_every_primitive(name):
    hand = get_hand(name)
    rotation, translation, joints = random_grasps(hand, 2, seed=11)
    T = hand.pose(rotation, translation, joints).primitive_poses()
    rng = np.random.default_rng(0)
    local = np.concatenate([_inside_points(p.kind, p.size, 20, rng) for p in hand.primitives])
    owner = np.repeat(np.arange(len(hand.primitives)), 20)
    local = torch.tensor(local)
    points = torch.einsum("bnij,nj->bni", T[:, owner, :3, :3], local) + T[:, owner, :3, 3]
    assert bool((hand.signed_distance(points, rotation, translation, joints) < 0).all())


def _dense_surface(hand, T: torch.Tensor, spacing: float = 1e-3) -> torch.Tensor:
    """Points exactly on every primitive's surface, about ``spacing`` apart, in the frame of T (G, 4, 4)."""
    import trimesh

    parts = []
    for k, p in enumerate(hand.primitives):
        mesh = primitive_mesh(p.kind, p.size)
        local, _ = trimesh.sample.sample_surface(mesh, int(mesh.area / spacing**2) + 200, seed=k)
        local = torch.tensor(np.asarray(local))
        for _ in range(3):  # project the tessellation's points onto the exact curved surface
            local = local.requires_grad_(True)
            d = primitive_sdf(p.kind, torch.tensor(p.size), local)
            (g,) = torch.autograd.grad(d.sum(), local)
            local = (local - d[:, None] * g).detach()
        parts.append(local @ T[k, :3, :3].T + T[k, :3, 3])
    return torch.cat(parts)


@pytest.mark.parametrize("name", hand_names())
def test_signed_distance_outside_matches_dense_surface_distance(name):
    hand = get_hand(name)
    rotation, translation, joints = random_grasps(hand, 1, seed=12)
    pose = hand.pose(rotation, translation, joints)
    surface = _dense_surface(hand, pose.primitive_poses()[0])
    g = torch.Generator().manual_seed(0)
    near = pose.surface_points()[0]
    near = near[torch.randint(0, near.shape[0], (300,), generator=g)]
    queries = near + 0.02 * torch.randn(300, 3, generator=g, dtype=torch.float64)
    sdf = hand.signed_distance(queries[None], rotation, translation, joints)[0]
    outside = sdf > 1e-3
    assert int(outside.sum()) > 50
    brute = torch.cat([torch.cdist(chunk, surface).min(dim=1).values
                       for chunk in queries[outside].split(25)])
    # samples lie on the surface, so their nearest one is never closer than the true distance
    assert float((sdf[outside] - brute).max()) < 1e-9
    assert float((brute - sdf[outside]).max()) < 1.5e-3


@pytest.mark.parametrize("name", ["shadow", "panda"])
def test_signed_distance_gradients_match_finite_differences(name):
    hand = get_hand(name)
    rotation, translation, joints = random_grasps(hand, 1, seed=13)
    g = torch.Generator().manual_seed(1)
    points = hand.surface_points(rotation, translation, joints) + 0.01 * torch.randn(
        1, hand.surface_link_index.numel(), 3, generator=g, dtype=torch.float64)

    def loss(t, q):
        return hand.signed_distance(points, rotation, t, q).sum()

    t, q = translation.clone().requires_grad_(True), joints.clone().requires_grad_(True)
    grad_t, grad_q = torch.autograd.grad(loss(t, q), (t, q))
    eps = 1e-6
    with torch.no_grad():
        for k in range(3):
            step = torch.zeros_like(translation)
            step[0, k] = eps
            fd = (loss(translation + step, joints) - loss(translation - step, joints)) / (2 * eps)
            assert float(grad_t[0, k]) == pytest.approx(float(fd), abs=1e-4)
        for k in range(hand.dof):
            step = torch.zeros_like(joints)
            step[0, k] = eps
            fd = (loss(translation, joints + step) - loss(translation, joints - step)) / (2 * eps)
            assert float(grad_q[0, k]) == pytest.approx(float(fd), abs=1e-4)


def test_fitted_primitives_enclose_their_points():
    rng = np.random.default_rng(3)
    angle, radial = rng.uniform(0, 2 * np.pi, 500), 0.01 * np.sqrt(rng.uniform(size=500))
    rods = np.stack([radial * np.cos(angle), radial * np.sin(angle), rng.uniform(-0.05, 0.05, 500)], 1)
    slab = rng.uniform(-1, 1, (500, 3)) * [0.03, 0.02, 0.01]  # flat: a box fits best
    for cloud, kind in ((rods, "capsule"), (slab, "box")):
        rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        cloud = cloud @ rotation.T + [0.1, -0.2, 0.3]
        fitted, size, T = fit_primitive(cloud)
        assert fitted == kind
        local = torch.tensor((cloud - T[:3, 3]) @ T[:3, :3])
        assert float(primitive_sdf(fitted, torch.tensor(size), local).max()) < 1e-9


@pytest.mark.parametrize("name", ["leap", "panda", "shadow"])
def test_mesh_collision_geoms_are_replaced_by_enclosing_primitives(name):
    from equigrasp.hands.meshes import mesh_of_geom

    hand = get_hand(name)
    model = hand.mj_model
    fitted = [p for p in hand.primitives if p.source.endswith("(fitted to mesh)")]
    assert fitted
    by_name = {model.geom(g).name or f"geom {g}": g for g in range(model.ngeom)}
    for p in fitted:
        vertices = mesh_of_geom(model, by_name[p.source.removesuffix(" (fitted to mesh)")]).vertices
        local = torch.tensor((vertices - p.T_link_primitive[:3, 3]) @ p.T_link_primitive[:3, :3])
        assert float(primitive_sdf(p.kind, torch.tensor(p.size), local).max()) < 1e-9


@pytest.mark.parametrize("kind", ["sphere", "capsule", "box", "cylinder", "ellipsoid"])
def test_lean_kernels_match_the_reference_primitive_sdf(kind):
    from equigrasp.hands.pose import lean_sdf

    g = torch.Generator().manual_seed(7)
    size = 0.005 + 0.03 * torch.rand(6, 3, generator=g, dtype=torch.float64)
    local = 0.05 * torch.randn(6, 400, 3, generator=g, dtype=torch.float64)
    reference = primitive_sdf(kind, size, local)  # (6, 400)
    x, y, z = (local[..., i].clone() for i in range(3))
    lean = lean_sdf(kind, x, y, z, tuple(size[:, i, None] for i in range(3)))
    assert bool((reference < 0).any()) and bool((reference > 0).any())
    assert float((lean - reference).abs().max()) < 1e-12


def _query_points(hand, pose, n: int, seed: int) -> torch.Tensor:
    """(B, n, 3) points within ~2 cm of the posed hand's surface (inside and outside)."""
    g = torch.Generator().manual_seed(seed)
    surface = pose.surface_points()
    pick = torch.randint(0, surface.shape[1], (n,), generator=g)
    return surface[:, pick] + 0.01 * torch.randn(surface.shape[0], n, 3, generator=g, dtype=surface.dtype)


def _reference(hand, pose, points: torch.Tensor) -> torch.Tensor:
    """(B, G, N) per-primitive SDF straight from geometry.primitives.primitive_sdf."""
    T = pose.primitive_poses()
    return torch.stack([primitive_sdf(p.kind, torch.as_tensor(p.size, dtype=points.dtype),
                                      (points - T[:, k, None, :3, 3]) @ T[:, k, :3, :3])
                        for k, p in enumerate(hand.primitives)], dim=1)


@pytest.mark.parametrize("name", hand_names())
def test_fast_signed_distance_equals_the_dense_reference(name, monkeypatch):
    import equigrasp.hands.pose as pose_module

    monkeypatch.setattr(pose_module, "_CHUNK", 5000)  # several blocks per primitive kind
    hand = get_hand(name)
    rotation, translation, joints = random_grasps(hand, 3, seed=14)
    pose = hand.pose(rotation, translation, joints)
    points = _query_points(hand, pose, 600, seed=2)
    reference = _reference(hand, pose, points).amin(dim=1)
    assert float((pose.primitive_signed_distance(points).amin(dim=1) - reference).abs().max()) < 1e-12
    assert 0.1 < float((reference < 0).double().mean()) < 0.9
    assert float((pose.signed_distance(points) - reference).abs().max()) < 1e-12
    for max_distance in (0.0, 0.003, -0.002):
        culled = pose.signed_distance(points, max_distance=max_distance)
        assert float((culled - reference.clamp_max(max_distance)).abs().max()) < 1e-12
    pose32 = hand.pose(rotation.float(), translation.float(), joints.float())
    for max_distance in (None, 0.0):
        d32 = pose32.signed_distance(points.float(), max_distance=max_distance).double()
        expected = reference if max_distance is None else reference.clamp_max(max_distance)
        assert float((d32 - expected).abs().max()) < 1e-6


@pytest.mark.parametrize("name", ["shadow", "leap"])
@pytest.mark.parametrize("max_distance", [None, 0.0, 0.004])
def test_signed_distance_gradients_equal_the_dense_reference(name, max_distance):
    hand = get_hand(name)
    rotation, translation, joints = random_grasps(hand, 2, seed=15)
    g = torch.Generator().manual_seed(3)
    weights = torch.rand(2, 500, generator=g, dtype=torch.float64)
    # where two primitives tie for nearest (LEAP's boxes share faces), autograd's amin splits
    # the gradient between them and signed_distance takes one: both are valid; leave ties out
    pose = hand.pose(rotation, translation, joints)
    two = _reference(hand, pose, _query_points(hand, pose, 500, seed=4)).topk(2, dim=1, largest=False).values
    weights = weights * (two[:, 1] - two[:, 0] > 1e-9)

    def gradients(evaluate):
        inputs = [x.clone().requires_grad_(True) for x in (rotation, translation, joints)]
        pose = hand.pose(*inputs)
        points = _query_points(hand, hand.pose(rotation, translation, joints), 500, seed=4).requires_grad_(True)
        loss = (evaluate(pose, points) * weights).sum()
        return torch.autograd.grad(loss, [*inputs, points])

    def reference(pose, points):
        d = _reference(hand, pose, points).amin(dim=1)
        return d if max_distance is None else d.clamp_max(max_distance)

    fast = gradients(lambda pose, points: pose.signed_distance(points, max_distance=max_distance))
    for label, a, b in zip(("rotation", "translation", "joints", "points"), fast, gradients(reference)):
        assert float((a - b).abs().max()) < 1e-9, label


def test_signed_distance_stays_differentiable_when_every_point_is_clamped():
    hand = get_hand("shadow")
    rotation, translation, joints = random_grasps(hand, 2, seed=16)
    t = translation.clone().requires_grad_(True)
    far = torch.full((2, 10, 3), 5.0, dtype=torch.float64)
    d = hand.signed_distance(far, rotation, t, joints, max_distance=0.0)
    assert bool((d == 0.0).all())
    (grad,) = torch.autograd.grad(d.sum(), t)
    assert bool((grad == 0).all())


@pytest.mark.parametrize("name", hand_names())
def test_contact_candidates_lie_on_the_collision_surface(name):
    """Candidates sit on the surface the SDF and the simulation see, normals = SDF gradient."""
    hand = get_hand(name)
    link = hand.contact_link_index
    # the open pose, any root pose: the whole hand's SDF
    rotation, translation, _ = random_grasps(hand, 4, seed=18)
    joints = hand.canonical_open_pose().double().expand(4, -1)
    points, normals = hand.contact_candidates(rotation, translation, joints)
    points = points.requires_grad_(True)
    d = hand.signed_distance(points, rotation, translation, joints)
    (grad,) = torch.autograd.grad(d.sum(), points)
    assert float(d.detach().abs().max()) < 1e-4
    assert float((grad - normals).abs().max()) < 1e-6
    # any joints: the SDF of the candidate's own link's primitives (rigid with the candidate)
    rotation, translation, joints = random_grasps(hand, 4, seed=17)
    pose = hand.pose(rotation, translation, joints)
    points, normals = pose.contact_candidates()
    points = points.requires_grad_(True)
    own = pose.link_signed_distance(points).gather(1, link.expand(4, 1, -1))[:, 0]
    (grad,) = torch.autograd.grad(own.sum(), points)
    assert float(own.detach().abs().max()) < 1e-4
    assert float((grad - normals).abs().max()) < 1e-6

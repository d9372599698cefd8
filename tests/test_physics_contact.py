"""Contact distance and GeoDexGrasp's losses (appendix eqs. 15-17) against direct loops and finite differences."""

from __future__ import annotations

import pytest
import torch
import trimesh

from equigrasp.errors import InvalidInputError
from equigrasp.objects import ObjectModel
from equigrasp.physics import (
    contact_distance,
    contact_distance_energy,
    contact_encouragement_loss,
    normal_signed_penetration_loss,
)

F64 = torch.float64


def clouds(seed=0, B=3, P=25, N=60):
    g = torch.Generator().manual_seed(seed)
    obj = torch.nn.functional.normalize(torch.randn(N, 3, generator=g, dtype=F64), dim=-1) * 0.03
    normals = torch.nn.functional.normalize(obj.clone(), dim=-1)  # outward on the sphere
    hand = torch.nn.functional.normalize(torch.randn(B, P, 3, generator=g, dtype=F64), dim=-1)
    hand = hand * (0.03 + 0.02 * torch.rand(B, P, 1, generator=g, dtype=F64) - 0.008)  # inside and outside
    return hand, obj, normals


def loop_contact_loss(hand, obj, threshold, eta, pool):
    """Eq. 15 by hand: per grasp (or pooled) sum of d_i over d_i < threshold, over |S| + eta."""
    sums, counts = [], []
    for b in range(hand.shape[0]):
        s, c = 0.0, 0
        for i in range(hand.shape[1]):
            d = min(float((hand[b, i] - o).norm()) for o in obj)
            if d < threshold:
                s, c = s + d, c + 1
        sums.append(s)
        counts.append(c)
    if pool:
        return torch.tensor(sum(sums) / (sum(counts) + eta), dtype=F64)
    return torch.tensor([s / (c + eta) for s, c in zip(sums, counts)], dtype=F64)


def loop_penetration_loss(hand, obj, normals):
    """Eqs. 16-17 by hand (inside iff (o - h).n_o > 0; per-grasp max depth; batch mean)."""
    per_grasp = []
    for b in range(hand.shape[0]):
        worst = 0.0
        for i in range(hand.shape[1]):
            d = [float((o - hand[b, i]).norm()) for o in obj]
            j = min(range(len(d)), key=d.__getitem__)
            if float((obj[j] - hand[b, i]) @ normals[j]) > 0:
                worst = max(worst, d[j])
        per_grasp.append(worst)
    return torch.tensor(per_grasp, dtype=F64)


@pytest.mark.parametrize("pool", [False, True])
def test_contact_encouragement_matches_loop(pool):
    hand, obj, _ = clouds()
    ours = contact_encouragement_loss(hand, obj, threshold=0.01, eta=1e-5, pool_batch=pool)
    ref = loop_contact_loss(hand, obj, 0.01, 1e-5, pool)
    assert ours.shape == ref.shape
    assert torch.allclose(ours, ref, atol=1e-12)
    assert float(ref.min()) > 0


def test_penetration_loss_matches_loop():
    hand, obj, normals = clouds(1)
    per_grasp = normal_signed_penetration_loss(hand, obj, normals, reduce=False)
    ref = loop_penetration_loss(hand, obj, normals)
    assert torch.allclose(per_grasp, ref, atol=1e-12)
    assert float(ref.min()) > 0
    assert normal_signed_penetration_loss(hand, obj, normals).item() == pytest.approx(float(ref.mean()), abs=1e-12)
    outside = hand / hand.norm(dim=-1, keepdim=True) * 0.05  # all hand points outside: no penalty
    assert float(normal_signed_penetration_loss(outside, obj, normals)) == 0.0


def test_loss_gradients_match_finite_differences():
    hand, obj, normals = clouds(2, B=2, P=10)
    h = hand.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda x: contact_encouragement_loss(x, obj, threshold=0.015), (h,))
    assert torch.autograd.gradcheck(lambda x: normal_signed_penetration_loss(x, obj, normals), (h,))
    o = obj.clone().requires_grad_()  # and with respect to the object cloud
    assert torch.autograd.gradcheck(lambda y: contact_encouragement_loss(hand, y, threshold=0.015), (o,))


def test_contact_distance_on_sphere_mesh():
    r = 0.03
    obj = ObjectModel("test/sphere", trimesh.creation.icosphere(subdivisions=5, radius=r))
    g = torch.Generator().manual_seed(4)
    contacts = torch.nn.functional.normalize(torch.randn(2, 12, 3, generator=g, dtype=F64), dim=-1)
    contacts = contacts * (r + 0.01 * torch.randn(2, 12, 1, generator=g, dtype=F64))
    d = contact_distance(obj, contacts)
    ref = contacts.norm(dim=-1) - r
    assert d.shape == (2, 12)
    assert torch.allclose(d, ref, atol=1e-4)  # icosphere(5) vs the ideal sphere
    assert torch.allclose(contact_distance_energy(obj, contacts), d.abs().sum(-1), atol=0)
    x = contacts[:1, :4].clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda p: contact_distance_energy(obj, p), (x,))


def test_bad_parameters_raise():
    hand, obj, _ = clouds()
    with pytest.raises(InvalidInputError, match="threshold"):
        contact_encouragement_loss(hand, obj, threshold=-1.0)
    with pytest.raises(InvalidInputError, match="hand_points"):
        contact_encouragement_loss(hand[0], obj)


def test_contact_distance_from_known_closest_points_matches_the_sdf_path():
    import trimesh as _trimesh

    obj = ObjectModel("box", _trimesh.creation.box((0.06, 0.04, 0.05)))
    g = torch.Generator().manual_seed(5)
    x = (torch.rand(4, 3, 3, generator=g, dtype=F64) - 0.5) * 0.12  # inside and outside
    a = x.clone().requires_grad_(True)
    ea = contact_distance_energy(obj, a)
    (ga,) = torch.autograd.grad(ea.sum(), a)
    closest, _ = obj.closest_points(x)
    b = x.clone().requires_grad_(True)
    eb = contact_distance_energy(None, b, closest=closest)
    (gb,) = torch.autograd.grad(eb.sum(), b)
    torch.testing.assert_close(eb, ea, atol=1e-12, rtol=0)
    torch.testing.assert_close(gb, ga, atol=1e-9, rtol=0)
    with pytest.raises(InvalidInputError, match="closest"):
        contact_distance_energy(None, b, closest=closest[:, :2])

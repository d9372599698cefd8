"""Signed distance and closest points: against trimesh and brute force, gradients, shapes, speed."""

from __future__ import annotations

import time

import igl
import numpy as np
import pytest
import torch
import trimesh

from equigrasp.errors import InvalidInputError
from equigrasp.objects import ObjectModel, load_object
from extras import needs_household


def _queries(obj: ObjectModel, n: int, seed: int) -> torch.Tensor:
    """(3n, 3) float64 points: along normals within +-1 cm, isotropic 2 cm blur, within 10 um."""
    g = torch.Generator().manual_seed(seed)
    p, normal = obj.sample_surface(n, generator=g, dtype=torch.float64)
    along = p + (torch.rand(n, 1, generator=g, dtype=torch.float64) * 0.02 - 0.01) * normal
    blur = p + 0.02 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    close = p + 1e-5 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    return torch.cat([along, blur, close])


def _brute_force_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    triangles = mesh.triangles
    out = []
    for p in points:
        closest = trimesh.triangles.closest_point(triangles, np.repeat(p[None], len(triangles), axis=0))
        out.append(np.linalg.norm(closest - p, axis=1).min())
    return np.array(out)


PRIMITIVES = ["primitives/box_x050_y030_z120", "primitives/sphere_r030", "primitives/torus_r040_t010",
              "primitives/capsule_r020_h120"]  # fmt: skip


@pytest.mark.parametrize("object_id", PRIMITIVES + [pytest.param("household/apple", marks=needs_household)])
def test_signed_distance_matches_trimesh(object_id):
    obj = load_object(object_id)
    q = _queries(obj, 100, seed=0)
    ours = obj.signed_distance(q).numpy()
    reference = -trimesh.proximity.signed_distance(obj.mesh, q.numpy())  # trimesh: positive inside
    np.testing.assert_allclose(ours, reference, atol=1e-4, rtol=0)
    closest, _ = obj.closest_points(q)
    reference_closest, reference_distance, _ = trimesh.proximity.closest_point(obj.mesh, q.numpy())
    np.testing.assert_allclose((closest - q).norm(dim=1).numpy(), reference_distance, atol=1e-4, rtol=0)
    np.testing.assert_allclose(obj.signed_distance(closest).numpy(), 0.0, atol=1e-9)


def test_distance_equals_brute_force_exactly():
    obj = load_object("primitives/torus_r040_t010")
    q = _queries(obj, 10, seed=1).numpy()
    ours = np.abs(obj.signed_distance(torch.from_numpy(q)).numpy())
    np.testing.assert_allclose(ours, _brute_force_distance(obj.mesh, q), atol=1e-12, rtol=1e-9)


def _overlapping_boxes_mesh() -> trimesh.Trimesh:
    """Two closed boxes concatenated without a boolean union: a 24 x 105 x 80 mm slab pokes 5 mm
    into the middle of the +y face of a 10 cm cube. The cube's +y triangles are partly buried in
    the slab, but their probe spots (centre, near the corners) all lie outside it."""
    cube = trimesh.creation.box((0.1, 0.1, 0.1))
    slab = trimesh.creation.box((0.024, 0.105, 0.08))
    slab.apply_translation((0.0, 0.0975, 0.0))
    return trimesh.util.concatenate([cube, slab])


def _exact_sign_mismatches(obj: ObjectModel, q: torch.Tensor) -> tuple[int, int]:
    """(signs differing from the exact winding number, points decided) for ``q`` (N, 3)."""
    distance = obj.signed_distance(q).numpy()
    winding = igl.winding_number(np.asarray(obj.mesh.vertices), np.asarray(obj.mesh.faces, dtype=np.int64), q.numpy())
    decided = np.abs(distance) > 1e-7
    return int(((distance < 0)[decided] != (winding > 0.5)[decided]).sum()), int(decided.sum())


@pytest.mark.parametrize(
    "object_id",
    ["primitives/torus_r030_t012", pytest.param("household/teapot", marks=needs_household),
     pytest.param("household/lightbulb", marks=needs_household)],
)  # fmt: skip
def test_sign_agrees_with_exact_winding_number(object_id):
    """The teapot self-intersects and the lightbulb's two parts overlap at a shallow angle (with
    only the face probe, 2 of these 3000 lightbulb points came out outside, +0.5 and +0.8 mm)."""
    obj = load_object(object_id)
    wrong, decided = _exact_sign_mismatches(obj, _queries(obj, 1000, seed=1))
    assert decided > 2900 and wrong == 0, f"{wrong} of {decided} signs differ ({obj.sdf.sign_method})"


def test_sign_is_exact_where_closed_bodies_overlap_without_a_union():
    obj = ObjectModel.from_trimesh(_overlapping_boxes_mesh(), "overlapping_boxes", repair=False)
    assert obj.sdf.sign_method == "hybrid"
    wrong, decided = _exact_sign_mismatches(obj, _queries(obj, 1000, seed=0))
    assert decided > 2900 and wrong == 0, f"{wrong} of {decided} signs differ"  # probe alone: 33 wrong
    # in front of the buried strip of the cube's +y face, 1..9 mm deep inside the slab
    q = torch.tensor([[0.0, 0.05 + h, 0.01] for h in (1e-6, 1e-3, 4e-3, 9e-3)], dtype=torch.float64)
    assert (obj.signed_distance(q) < 0).all()


def test_known_values_on_a_box():
    obj = ObjectModel.from_trimesh(trimesh.creation.box((0.1, 0.06, 0.04)), "box")
    q = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.05], [0.08, 0.0, 0.0], [0.08, 0.06, 0.0]], dtype=torch.float64)
    expected = torch.tensor([-0.02, 0.03, 0.03, np.hypot(0.03, 0.03)], dtype=torch.float64)
    torch.testing.assert_close(obj.signed_distance(q), expected, atol=1e-12, rtol=0)
    closest, normal = obj.closest_points(q)
    torch.testing.assert_close(closest[1], torch.tensor([0.0, 0.0, 0.02], dtype=torch.float64))
    torch.testing.assert_close(normal[3], torch.tensor([1.0, 1.0, 0.0], dtype=torch.float64) / np.sqrt(2))


def test_gradient_matches_finite_differences():
    obj = load_object("primitives/torus_r040_t010")
    g = torch.Generator().manual_seed(3)
    p, normal = obj.sample_surface(40, generator=g, dtype=torch.float64)
    q = (p + (torch.rand(40, 1, generator=g, dtype=torch.float64) * 0.01 - 0.005) * normal).requires_grad_(True)
    obj.signed_distance(q).sum().backward()
    h = 1e-6
    numeric = torch.stack(
        [(obj.signed_distance(q.detach() + h * e) - obj.signed_distance(q.detach() - h * e)) / (2 * h)
         for e in torch.eye(3, dtype=torch.float64)], dim=1,
    )  # fmt: skip
    torch.testing.assert_close(q.grad, numeric, atol=1e-6, rtol=0)
    torch.testing.assert_close(q.grad.norm(dim=1), torch.ones(40, dtype=torch.float64))


def test_gradcheck_on_faces_edges_and_corners_of_a_box():
    obj = ObjectModel.from_trimesh(trimesh.creation.box((0.1, 0.06, 0.04)), "box")
    # face region (inside and outside), edge region, corner region
    q = torch.tensor(
        [[0.01, 0.005, 0.015], [0.01, 0.005, 0.03], [0.07, 0.0, 0.035], [0.07, 0.05, 0.04]],
        dtype=torch.float64, requires_grad=True,
    )  # fmt: skip
    assert torch.autograd.gradcheck(obj.signed_distance, (q,), eps=1e-7, atol=1e-6)
    assert torch.autograd.gradcheck(lambda x: obj.closest_points(x)[0], (q,), eps=1e-7, atol=1e-6)


def test_gradient_on_the_surface_is_the_outward_normal():
    obj = ObjectModel.from_trimesh(trimesh.creation.box((0.1, 0.06, 0.04)), "box")
    q = torch.tensor([[0.01, 0.01, 0.02]], dtype=torch.float64, requires_grad=True)
    obj.signed_distance(q).sum().backward()
    torch.testing.assert_close(q.grad, torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64))


def test_batched_shapes_dtype_and_normals():
    obj = load_object("primitives/sphere_r030")
    q = torch.randn(4, 5, 3, generator=torch.Generator().manual_seed(3)) * 0.05
    d = obj.signed_distance(q)
    assert d.shape == (4, 5) and d.dtype == torch.float32
    closest, normal = obj.closest_points(q)
    assert closest.shape == normal.shape == (4, 5, 3)
    torch.testing.assert_close(normal.norm(dim=-1), torch.ones(4, 5))
    # the normal points from the closest point towards outside points and away from inside ones
    direction = ((q - closest) * normal).sum(-1)
    torch.testing.assert_close(direction, d, atol=1e-6, rtol=1e-4)
    assert obj.signed_distance(torch.zeros(0, 3)).shape == (0,)


def test_bad_queries_are_rejected():
    obj = load_object("primitives/sphere_r030")
    with pytest.raises(InvalidInputError, match="shape"):
        obj.signed_distance(torch.zeros(5, 2))
    with pytest.raises(InvalidInputError, match="NaN"):
        obj.signed_distance(torch.tensor([[float("nan"), 0.0, 0.0]]))


def test_speed_for_synthesis_batches():
    obj = load_object("primitives/torus_r040_t010")  # 9,216 faces
    obj.sdf  # build once
    q = _queries(obj, 700, seed=4)[:2048].float().requires_grad_(True)
    start = time.perf_counter()
    obj.signed_distance(q).sum().backward()
    elapsed = time.perf_counter() - start
    assert elapsed < 0.25, f"2048 SDF queries + backward took {elapsed * 1e3:.0f} ms (expected ~10 ms)"


def test_gradients_keep_the_shape_of_batched_queries():
    """(B, N, 3) queries: autograd must get (B, N, 3) gradients back (it once got (B*N, 3))."""
    obj = load_object("primitives/sphere_r030")
    points = (0.05 * torch.randn(2, 7, 3, generator=torch.Generator().manual_seed(0))).double()
    points.requires_grad_(True)
    obj.signed_distance(points).sum().backward()
    flat = points.detach().reshape(-1, 3).requires_grad_(True)
    obj.signed_distance(flat).sum().backward()
    torch.testing.assert_close(points.grad, flat.grad.reshape(2, 7, 3), atol=0, rtol=0)
    # a tessellated sphere at the origin: the gradient is nearly radial
    radial = torch.nn.functional.normalize(points.detach(), dim=-1)
    torch.testing.assert_close(points.grad, radial, atol=0.05, rtol=0)
    points.grad = None
    closest, _ = obj.closest_points(points)
    closest.sum().backward()
    assert points.grad.shape == (2, 7, 3)

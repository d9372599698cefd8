"""Face-face crossings and body counts, against libigl's triangle-triangle test."""

from __future__ import annotations

import igl
import numpy as np
import trimesh

from equigrasp.objects.intersections import body_count, crossing_faces


def _soup(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random triangles (about 0.3 across) in the unit cube, sharing no vertex."""
    rng = np.random.default_rng(seed)
    centres = rng.random((n, 1, 3))
    vertices = (centres + 0.15 * rng.standard_normal((n, 3, 3))).reshape(-1, 3)
    return vertices, np.arange(3 * n, dtype=np.int64).reshape(n, 3)


def test_crossings_match_brute_force_triangle_tests():
    vertices, faces = _soup(60, seed=0)
    tri = vertices[faces]
    expected = np.zeros(len(faces), dtype=bool)
    for i in range(len(faces)):
        for j in range(i + 1, len(faces)):
            hit, coplanar, _, _ = igl.tri_tri_intersection_test_3d(*(tri[i, k][None] for k in range(3)),
                                                                   *(tri[j, k][None] for k in range(3)))
            if hit and not coplanar:
                expected[i] = expected[j] = True
    assert 5 < expected.sum() < len(faces)  # the soup has both kinds
    np.testing.assert_array_equal(crossing_faces(vertices, faces), expected)


def test_faces_sharing_a_vertex_count_only_when_they_cross_elsewhere():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],  # a triangle in z = 0
                         [0.2, 0.2, -0.5], [0.3, 0.2, 0.5],  # with vertex 0: pierces it
                         [-1, 0, 0.3], [0, -1, 0.3]], dtype=np.float64)  # with vertex 0: clear of it
    faces = np.array([[0, 1, 2], [0, 3, 4], [0, 5, 6]], dtype=np.int64)
    np.testing.assert_array_equal(crossing_faces(vertices, faces), [True, True, False])


def test_clean_closed_meshes_have_no_crossings_and_overlapping_boxes_do():
    for mesh in (trimesh.creation.icosphere(3, 0.05), trimesh.creation.torus(0.04, 0.01), trimesh.creation.box()):
        assert not crossing_faces(np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)).any()
    cube, slab = trimesh.creation.box((0.1, 0.1, 0.1)), trimesh.creation.box((0.024, 0.105, 0.08))
    slab.apply_translation((0.0, 0.0975, 0.0))
    both = trimesh.util.concatenate([cube, slab])
    crossed = crossing_faces(np.asarray(both.vertices), np.asarray(both.faces, dtype=np.int64))
    assert crossed[:12].sum() == 2 and crossed[12:].sum() == 8  # cube's +y pair; slab's 4 side walls
    assert body_count(np.asarray(both.faces), len(both.vertices) + 1) == 2  # an unused vertex is no body

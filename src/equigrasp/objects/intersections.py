"""Which faces of a triangle mesh cross another part of the same mesh (overlapping bodies,
self-intersections), and how many separate bodies a mesh has.

Two triangles that share no vertex intersect iff an edge of one meets the other (the ends of
their intersection segment lie on edges). Two that share one vertex ``s`` meet elsewhere iff the
edge opposite ``s`` in one meets the other (their intersection is a segment from ``s``); this
matters where bodies are glued at merged vertices. Faces sharing an edge are skipped. Candidate
pairs come from an R-tree over the face bounding boxes (``rtree``); the edge-triangle test uses
float64 orientation predicates and counts touching as meeting, so it errs towards reporting a
crossing. Coplanar pairs are not reported.
"""

from __future__ import annotations

import numpy as np
from rtree import index
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

_PAIR_CHUNK = 1 << 16


def body_count(faces: np.ndarray, num_vertices: int) -> int:
    """Connected pieces of the face graph (faces sharing a vertex); unreferenced vertices ignored.

    Args:
        faces: (F, 3) int vertex indices. num_vertices: V.
    """
    rows, cols = faces.reshape(-1), faces[:, [1, 2, 0]].reshape(-1)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(num_vertices, num_vertices))
    count, _ = connected_components(graph, directed=False)
    unused = num_vertices - len(np.unique(faces))
    return int(count) - unused


def crossing_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) bool: the face meets a face it shares no edge with, other than at a shared vertex.

    Args:
        vertices: (V, 3) float64. faces: (F, 3) int64.
    """
    tri = vertices[faces]  # (F, 3, 3)
    first, second = _overlapping_boxes(tri.min(axis=1), tri.max(axis=1))
    crossed = np.zeros(len(faces), dtype=bool)
    for start in range(0, len(first), _PAIR_CHUNK):
        i, j = first[start:start + _PAIR_CHUNK], second[start:start + _PAIR_CHUNK]
        same = faces[i][:, :, None] == faces[j][:, None, :]  # (M, 3, 3): corner of i == corner of j
        shared = same.sum(axis=(1, 2))
        hit = np.zeros(len(i), dtype=bool)
        apart = shared == 0
        hit[apart] = _triangles_meet(tri[i[apart]], tri[j[apart]])
        one = np.flatnonzero(shared == 1)
        if len(one):
            corner_i, corner_j = same[one].any(axis=2).argmax(axis=1), same[one].any(axis=1).argmax(axis=1)
            hit[one] = _far_edges_meet(tri[i[one]], corner_i, tri[j[one]], corner_j)
        crossed[i[hit]] = True
        crossed[j[hit]] = True
    return crossed


def _overlapping_boxes(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)``, ``i < j``, of boxes ``[lo, hi] (N, 3)`` that overlap (closed)."""
    properties = index.Property()
    properties.dimension = 3
    tree = index.Index((np.arange(len(lo), dtype=np.int64), lo, hi), properties=properties)
    ids, counts = tree.intersection_v(lo, hi)
    query = np.repeat(np.arange(len(lo)), counts.astype(np.int64))
    ids = ids.astype(np.int64)
    keep = query < ids
    return query[keep], ids[keep]


def _triangles_meet(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M,) bool for triangle pairs ``a, b (M, 3, 3)``: an edge of one meets the other."""
    hit = np.zeros(len(a), dtype=bool)
    for k in range(3):
        hit |= _segment_meets_triangle(a[:, k], a[:, (k + 1) % 3], b)
        hit |= _segment_meets_triangle(b[:, k], b[:, (k + 1) % 3], a)
    return hit


def _far_edges_meet(a: np.ndarray, corner_a: np.ndarray, b: np.ndarray, corner_b: np.ndarray) -> np.ndarray:
    """(M,) bool for triangle pairs sharing the vertex at ``a[:, corner_a] == b[:, corner_b]``: the
    edge opposite the shared vertex in one meets the other triangle."""
    rows = np.arange(len(a))
    hit = _segment_meets_triangle(a[rows, (corner_a + 1) % 3], a[rows, (corner_a + 2) % 3], b)
    return hit | _segment_meets_triangle(b[rows, (corner_b + 1) % 3], b[rows, (corner_b + 2) % 3], a)


def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(M,) six times the signed volume of the tetrahedra ``(a, b, c, d)``."""
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))


def _segment_meets_triangle(p: np.ndarray, q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(M,) bool: segment ``p q (M, 3)`` meets triangle ``tri (M, 3, 3)`` (touching counts; a
    segment lying in the triangle's plane does not)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    side_p, side_q = _orient(a, b, c, p), _orient(a, b, c, q)
    crosses_plane = (side_p * side_q <= 0.0) & ~((side_p == 0.0) & (side_q == 0.0))
    u, v, w = _orient(p, q, a, b), _orient(p, q, b, c), _orient(p, q, c, a)
    inside = ((u >= 0) & (v >= 0) & (w >= 0)) | ((u <= 0) & (v <= 0) & (w <= 0))
    return crosses_plane & inside

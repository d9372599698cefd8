"""Point-cloud operations in pure torch (+ scipy for the normal-orientation graph).

Every function takes ``(N, 3)`` or batched ``(B, N, 3)`` points and returns matching shapes.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree

from equigrasp.errors import InvalidInputError, require
from equigrasp.geometry.so3 import check_last_dims

ORIENTATIONS = ("outward", "viewpoint", "none")
_KNN_CHUNK_ELEMENTS = 1 << 22  # query rows per chunk * N stays below this


def check_cloud(cloud: torch.Tensor, where: str) -> torch.Tensor:
    """Raise InvalidInputError unless ``cloud`` is a finite float (N, 3) or (N, 6) tensor, N >= 1."""
    require(isinstance(cloud, torch.Tensor) and cloud.is_floating_point(),
            f"{where}: cloud must be a float torch.Tensor of shape (N, 3) or (N, 6); "
            f"got {type(cloud).__name__}")
    require(cloud.ndim == 2 and cloud.shape[1] in (3, 6) and cloud.shape[0] >= 1,
            f"{where}: cloud must have shape (N, 3) points or (N, 6) points + normals, "
            f"got {tuple(cloud.shape)}")
    require(bool(torch.isfinite(cloud).all()), f"{where}: cloud has NaN or infinite values")
    return cloud


def _batched(points: torch.Tensor, name: str) -> tuple[torch.Tensor, bool]:
    check_last_dims(points, (3,), name)
    if points.dim() not in (2, 3):
        raise InvalidInputError(f"{name} must be (N, 3) or (B, N, 3), got {tuple(points.shape)}")
    return (points[None], True) if points.dim() == 2 else (points, False)


FPS_STARTS = ("first", "random", "farthest")


def farthest_point_sampling(
    points: torch.Tensor, k: int, *, generator: torch.Generator | None = None, start: str | None = None
) -> torch.Tensor:
    """Indices ``(B, k)`` (or ``(k,)``) of ``k`` farthest-point samples of ``points (B, N, 3)``.

    Greedy: each next point maximises the distance to those already chosen (ties: the lowest
    index). ``O(k N)``, no gradient. Indices repeat only when a cloud has fewer than ``k``
    distinct points. ``start``, where each cloud's first sample is (one of ``FPS_STARTS``):

    * ``"first"`` (the default without a generator): index 0, deterministic;
    * ``"random"`` (the default with ``generator``): an index drawn from ``generator`` (on the
      generator's device);
    * ``"farthest"``: the point farthest from the cloud's centroid, deterministic and, for a
      cloud without distance ties, independent of the points' order (the point encoders' start).
      Ties are broken as if that point had been swapped with point 0 (how the shipped models
      were trained).
    """
    pts, unbatched = _batched(points, "points")
    B, N, _ = pts.shape
    if not 1 <= k <= N:
        raise InvalidInputError(f"k must be in [1, N={N}] for farthest_point_sampling, got {k}")
    start = ("first" if generator is None else "random") if start is None else start
    if start not in FPS_STARTS:
        raise InvalidInputError(f"start={start!r}; choose one of {', '.join(FPS_STARTS)}")
    if (start == "random") != (generator is not None):
        raise InvalidInputError(f"start={start!r} with generator={type(generator).__name__}: a generator is "
                                "needed by, and only used by, start='random'")
    with torch.no_grad():
        pts = pts.detach()
        if start == "farthest":
            rows = torch.arange(B, device=pts.device)
            far = (pts - pts.mean(1, keepdim=True)).square().sum(-1).argmax(-1)  # (B,)
            order = torch.arange(N, device=pts.device).repeat(B, 1)
            order[rows, far] = 0
            order[:, 0] = far  # swap the start with point 0, then sample from index 0
            swapped = torch.gather(pts, 1, order[..., None].expand(-1, -1, 3))
            chosen = order.gather(1, _greedy(swapped, k, torch.zeros_like(far)))
        elif start == "random":
            first = torch.randint(N, (B,), generator=generator, device=generator.device).to(pts.device)
            chosen = _greedy(pts, k, first)
        else:
            chosen = _greedy(pts, k, torch.zeros(B, dtype=torch.long, device=pts.device))
    return chosen[0] if unbatched else chosen


def _greedy(pts: torch.Tensor, k: int, current: torch.Tensor) -> torch.Tensor:
    """FPS indices (B, k) of ``pts`` (B, N, 3) from the start indices ``current`` (B,)."""
    B, N, _ = pts.shape
    rows = torch.arange(B, device=pts.device)
    chosen = torch.empty(B, k, dtype=torch.long, device=pts.device)
    min_d2 = torch.full((B, N), float("inf"), dtype=pts.dtype, device=pts.device)
    for i in range(k):
        chosen[:, i] = current
        d2 = ((pts - pts[rows, current][:, None, :]) ** 2).sum(-1)
        min_d2 = torch.minimum(min_d2, d2)
        current = min_d2.argmax(-1)
    return chosen


def knn(query: torch.Tensor, points: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """k nearest ``points (B, N, 3)`` of each ``query (B, M, 3)`` (or unbatched ``(M, 3)``, ``(N, 3)``).

    Returns ``(dist (B, M, k), idx (B, M, k))``: Euclidean distances, ascending, exact (no
    ``|a|^2 + |b|^2 - 2ab`` cancellation); differentiable in ``dist``. Chunked over queries.
    """
    q, unbatched = _batched(query, "query")
    p, _ = _batched(points, "points")
    if q.shape[0] != p.shape[0] and p.shape[0] != 1:
        raise InvalidInputError(f"query batch {q.shape[0]} and points batch {p.shape[0]} differ; give equal B")
    N = p.shape[1]
    if not 1 <= k <= N:
        raise InvalidInputError(f"k must be in [1, N={N}] for knn, got {k}")
    p = p.expand(q.shape[0], -1, -1)
    rows = max(1, _KNN_CHUNK_ELEMENTS // max(N * q.shape[0], 1))
    dists, idxs = [], []
    for chunk in q.split(rows, dim=1):
        d = torch.cdist(chunk, p, compute_mode="donot_use_mm_for_euclid_dist")
        dist, idx = d.topk(k, dim=-1, largest=False, sorted=True)
        dists.append(dist)
        idxs.append(idx)
    dist, idx = torch.cat(dists, dim=1), torch.cat(idxs, dim=1)
    return (dist[0], idx[0]) if unbatched else (dist, idx)


def _pca_normals(pts: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Smallest-eigenvalue eigenvector of each neighbourhood covariance; ``(B, N, 3)``."""
    nbrs = torch.gather(pts[:, None].expand(-1, pts.shape[1], -1, -1), 2, idx[..., None].expand(-1, -1, -1, 3))
    centred = nbrs - nbrs.mean(dim=2, keepdim=True)
    cov = centred.transpose(-1, -2) @ centred
    return torch.linalg.eigh(cov.double())[1][..., :, 0].to(pts.dtype)


def _orient_outward(p: np.ndarray, n: np.ndarray, idx: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Hoppe et al. 1992: propagate signs over the kNN-graph MST, then face away from the centroid.

    Edge weight ``1 - |n_i . n_j|`` (plus ``1e-3 d_ij / mean d`` to prefer short edges among
    equally parallel ones and to keep weights positive). Each connected component is flipped as a
    whole so that most of its normals satisfy ``n . (p - centroid) > 0``.
    """
    N, k = idx.shape
    rows = np.repeat(np.arange(N), k - 1)
    cols, d = idx[:, 1:].reshape(-1), dist[:, 1:].reshape(-1)
    weight = 1.0 - np.abs((n[rows] * n[cols]).sum(-1)) + 1e-3 * d / max(d.mean(), 1e-30) + 1e-12
    graph = coo_matrix((weight, (rows, cols)), shape=(N, N)).tocsr()
    tree = minimum_spanning_tree(graph.maximum(graph.T))
    tree = tree + tree.T
    n_comp, labels = connected_components(tree, directed=False)
    parent = np.arange(N)
    for c in range(n_comp):
        root = int(np.flatnonzero(labels == c)[0])
        order, pred = breadth_first_order(tree, root, directed=False, return_predecessors=True)
        parent[order[1:]] = pred[order[1:]]
    edge_sign = np.where((n * n[parent]).sum(-1) < 0, -1.0, 1.0)
    # pointer jumping: sign(i) = product of edge signs on the path from i to its root
    sign, anc = edge_sign.copy(), parent.copy()
    while np.any(anc != anc[anc]):  # roots are their own parent and have edge sign 1
        sign, anc = sign * sign[anc], anc[anc]
    oriented = n * sign[:, None]
    outward = ((p - p.mean(0)) * oriented).sum(-1) > 0
    votes = np.bincount(labels, weights=np.where(outward, 1.0, -1.0), minlength=n_comp)
    return oriented * np.where(votes[labels] < 0, -1.0, 1.0)[:, None]


def estimate_normals(
    points: torch.Tensor, k: int = 16, orient: str = "outward", viewpoint: torch.Tensor | None = None
) -> torch.Tensor:
    """Unit normals ``(N, 3)`` / ``(B, N, 3)`` by local PCA over the ``k`` nearest neighbours.

    orient:
        ``"outward"``: consistent over the surface by MST propagation (Hoppe 1992), then each
        connected piece flipped so the majority points away from the cloud centroid (right for
        closed, roughly star-shaped objects).
        ``"viewpoint"``: each normal turned toward ``viewpoint (3,)`` or ``(B, 3)``, in the points'
        frame (depth-camera clouds: the camera origin).
        ``"none"``: the raw PCA sign.
    No gradient flows (orientation is discrete).
    """
    pts, unbatched = _batched(points, "points")
    if orient not in ORIENTATIONS:
        raise InvalidInputError(f"orient must be one of {ORIENTATIONS}, got {orient!r}")
    if orient == "viewpoint" and viewpoint is None:
        raise InvalidInputError("orient='viewpoint' needs viewpoint=(3,) or (B, 3), e.g. the camera position")
    if not 3 <= k <= pts.shape[1]:
        raise InvalidInputError(f"k must be in [3, N={pts.shape[1]}] for estimate_normals, got {k}")
    with torch.no_grad():
        pts = pts.detach()
        dist, idx = knn(pts, pts, k)
        normals = _pca_normals(pts, idx)
        if orient == "viewpoint":
            vp = torch.as_tensor(viewpoint, dtype=pts.dtype, device=pts.device).reshape(-1, 1, 3)
            flip = ((vp - pts) * normals).sum(-1, keepdim=True) < 0
            normals = torch.where(flip, -normals, normals)
        elif orient == "outward":
            out = [_orient_outward(p.double().numpy(), n.double().numpy(), i.numpy(), d.double().numpy())
                   for p, n, i, d in zip(pts.cpu(), normals.cpu(), idx.cpu(), dist.cpu())]
            normals = torch.as_tensor(np.stack(out), dtype=pts.dtype, device=pts.device)
    return normals[0] if unbatched else normals


def patch_indices(points: np.ndarray, size: int) -> list[np.ndarray]:
    """Split points (n, 3) into patches of at most ``size`` nearby points: median cuts along the
    longest extent, recursively. Returns the index array of each patch (together: 0..n-1 once)."""
    if size < 1:
        raise InvalidInputError(f"patch size must be >= 1, got {size}")
    points = np.asarray(points, dtype=np.float64)

    def split(index: np.ndarray) -> list[np.ndarray]:
        if len(index) <= size:
            return [index]
        p = points[index]
        order = index[np.argsort(p[:, int(np.ptp(p, axis=0).argmax())], kind="stable")]
        half = len(order) // 2
        return split(order[:half]) + split(order[half:])

    return split(np.arange(len(points)))

"""Self-penetration of a hand between the links that may collide.

Primitive form (the default, :func:`self_penetration_depth`): every collision primitive's
surface carries a fixed, evenly spread sample (farthest-point thinned, projected exactly onto
the primitive's surface, about ``spacing`` apart); a sample point of link ``a`` is scored with
the EXACT signed distance of every primitive of every link ``b`` that may collide with ``a``
(:attr:`HandModel.self_collision_pairs`); its depth is ``relu(-min d)``. Primitive/patch
blocks whose bounding spheres do not meet are skipped (their depth is exactly 0 anyway).

What it measures: a pair that does not overlap scores exactly 0. For two capsules (or spheres)
with radii ``r_a, r_b`` whose axes are ``d`` apart, the largest depth over both samples is never
more than ``min(r_a + r_b - d, max(r_a, r_b))`` (a surface point can be at most ``r`` inside a
capsule) and equals the true overlap ``r_a + r_b - d`` while ``d >= max(r_a, r_b)``; deeper
crossings read less than the overlap. Sampling under-reads the peak by up to about
``spacing^2 / (2 r)`` (0.45 mm for 2.5 mm spacing on a 7 mm capsule) and can miss an overlap
shallower than that; the energy (a sum over points) keeps growing with the overlapping area.

Keypoint form (:func:`keypoint_self_penetration`): DexGraspNet's ``E_spen``, a hinge on
pairwise distances of per-link keypoints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import trimesh

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.pointcloud import farthest_point_sampling, patch_indices
from equigrasp.geometry.primitives import primitive_sdf
from equigrasp.hands.collision import primitive_mesh
from equigrasp.hands.model import HandModel
from equigrasp.hands.pose import HandPose
from equigrasp.physics._checks import batched_points, positive

_OVERSAMPLE = 4  # dense samples per kept point before farthest-point thinning


@dataclass(frozen=True)
class SelfCollisionPoints:
    """Surface samples of a hand's collision primitives, in small patches, and what may collide.

    Each primitive's sample is split (median cuts along the longest extent) into patches of at
    most ``patch_size`` nearby points, so that culling by bounding spheres is tight even next to
    a large primitive (the Shadow forearm).

    Attributes:
        points: (C, P, 3) float64 patch points in the frame of their link, padded to P (the
            padding repeats a real point); valid: (C, P) bool, False on padding.
        patch_primitive: (C,) primitive of each patch (``hand.primitives`` order).
        patch_center: (C, 3), patch_radius: (C,): bounding sphere of each patch, link frame.
        kind: (G,) primitive kinds; size: (G, 3) MuJoCo sizes; link: (G,) link of each primitive.
        bound: (G,) radius of each primitive's bounding sphere about its own centre (m).
        may_collide: (G, G) bool, symmetric: primitives on links that may collide.
        spacing: the target distance between neighbouring samples (m).

    Build with :meth:`for_hand`; pass to :func:`self_penetration_depth` with poses of that hand.
    """

    points: np.ndarray
    valid: np.ndarray
    patch_primitive: np.ndarray
    patch_center: np.ndarray
    patch_radius: np.ndarray
    kind: tuple[str, ...]
    size: np.ndarray
    link: np.ndarray
    bound: np.ndarray
    may_collide: np.ndarray
    spacing: float

    @classmethod
    def for_hand(cls, hand: HandModel, *, spacing: float = 0.004, min_per_primitive: int = 8,
                 max_per_primitive: int = 512, patch_size: int = 32, seed: int = 0) -> SelfCollisionPoints:
        """Sample every primitive of ``hand`` with about ``area / spacing^2`` points (clipped).

        Deterministic for a given ``seed``. At the defaults: Shadow 4648 points, Allegro 5535,
        LEAP 11910, Panda 1468.
        """
        spacing = positive(spacing, "spacing")
        if not 1 <= min_per_primitive <= max_per_primitive or patch_size < 1:
            raise InvalidInputError(f"need 1 <= min_per_primitive <= max_per_primitive and patch_size >= 1, got "
                                    f"{min_per_primitive}, {max_per_primitive}, {patch_size}")
        prims = hand.primitives
        patches, owner = [], []
        for k, prim in enumerate(prims):
            mesh = primitive_mesh(prim.kind, prim.size)
            n = int(np.clip(round(mesh.area / spacing**2), min_per_primitive, max_per_primitive))
            local = primitive_surface_points(prim.kind, prim.size, mesh, n, seed + k)
            T = prim.T_link_primitive
            for patch in split_patches(local @ T[:3, :3].T + T[:3, 3], patch_size):
                patches.append(patch)
                owner.append(k)
        width = max(len(p) for p in patches)
        points = np.stack([np.concatenate([p, np.repeat(p[:1], width - len(p), 0)]) for p in patches])
        valid = np.arange(width)[None] < np.array([len(p) for p in patches])[:, None]
        centers = np.stack([p.mean(0) for p in patches])
        radii = np.array([np.linalg.norm(p - c, axis=1).max() for p, c in zip(patches, centers)])
        link = np.array([p.link for p in prims])
        pairs = hand.self_collision_link_index.numpy()
        links = np.zeros((len(hand.link_names),) * 2, dtype=bool)
        links[pairs[:, 0], pairs[:, 1]] = links[pairs[:, 1], pairs[:, 0]] = True
        return cls(points, valid, np.array(owner), centers, radii, tuple(p.kind for p in prims),
                   np.stack([np.asarray(p.size, np.float64) for p in prims]), link,
                   np.array([bounding_radius(p.kind, p.size) for p in prims]), links[link][:, link], spacing)

    @property
    def num_points(self) -> int:
        """N, the number of real sample points (the columns of :func:`self_penetration_depth`)."""
        return int(self.valid.sum())

    def primitive_points(self, primitive: int) -> np.ndarray:
        """(n, 3) the samples of one primitive, in its link's frame, in column order."""
        rows = self.patch_primitive == primitive
        return self.points[rows][self.valid[rows]]


def split_patches(points: np.ndarray, size: int) -> list[np.ndarray]:
    """Split points (n, 3) by median cuts along the longest extent into patches of <= ``size``."""
    return [points[index] for index in patch_indices(points, size)]


def bounding_radius(kind: str, size: np.ndarray) -> float:
    """Radius of a ball about the primitive's centre that contains it (MuJoCo sizes)."""
    s = np.asarray(size, dtype=np.float64)
    return float({"sphere": s[0], "capsule": s[0] + s[1], "cylinder": np.hypot(s[0], s[1]),
                  "box": np.linalg.norm(s[:3]), "ellipsoid": s[:3].max()}[kind])


def primitive_surface_points(kind: str, size: np.ndarray, mesh: trimesh.Trimesh, n: int, seed: int) -> np.ndarray:
    """(n, 3) evenly spread points on a primitive's exact surface, in the primitive frame.

    Area-uniform samples of its tessellation (``_OVERSAMPLE * n``), thinned by farthest-point
    sampling, then moved onto the exact surface along the SDF gradient (``p - d grad d``).
    """
    dense, _ = trimesh.sample.sample_surface(mesh, _OVERSAMPLE * n, seed=seed)
    dense = torch.as_tensor(np.asarray(dense), dtype=torch.float64)
    kept = dense[farthest_point_sampling(dense, n)].requires_grad_(True)
    size_t = torch.as_tensor(np.asarray(size, dtype=np.float64))
    d = primitive_sdf(kind, size_t, kept)
    (grad,) = torch.autograd.grad(d.sum(), kept)
    return (kept - d[:, None] * grad).detach().numpy()


def _meeting_blocks(T_link: torch.Tensor, T_prim: torch.Tensor, s: SelfCollisionPoints):
    """(b, g, c) index triples: primitive g may collide with patch c in grasp b and their bounding
    spheres meet. No gradient (it only selects work)."""
    with torch.no_grad():
        dtype, device = T_link.dtype, T_link.device
        T_c = T_link[:, torch.as_tensor(s.link[s.patch_primitive], device=device)]  # (B, C, 4, 4)
        c = torch.as_tensor(s.patch_center, dtype=dtype, device=device)
        c_c = torch.einsum("bcij,cj->bci", T_c[..., :3, :3], c) + T_c[..., :3, 3]
        gap = torch.cdist(T_prim[..., :3, 3], c_c)  # (B, G, C)
        reach = (torch.as_tensor(s.bound, dtype=dtype, device=device)[:, None]
                 + torch.as_tensor(s.patch_radius, dtype=dtype, device=device)[None])
        allowed = torch.as_tensor(s.may_collide[:, s.patch_primitive], device=device)  # (G, C)
        return ((gap < reach) & allowed).nonzero(as_tuple=True)


def self_penetration_depth(pose: HandPose, samples: SelfCollisionPoints) -> torch.Tensor:
    """Depth (B, N) of each primitive sample point inside the primitives it may collide with.

    ``depth_n = relu(-min_g d_g(x_n))`` over primitives ``g`` on links that may collide with the
    link of point ``n``; ``x_n`` is the posed sample point (object frame), ``d_g`` the exact SDF.
    Columns: the real sample points, patch by patch (primitive 0's patches first). Memory: about
    ``B * (meeting blocks per grasp, tens) * patch_size`` points. Differentiable in the pose.
    """
    T = pose.links
    T_prim = pose.primitive_poses()
    if T_prim.shape[1] != len(samples.kind) or int(samples.link.max()) >= T.shape[1]:
        raise InvalidInputError(f"samples hold {len(samples.kind)} primitives, the pose's hand has {T_prim.shape[1]}; "
                                "build them with SelfCollisionPoints.for_hand(hand) of the posed hand")
    B, (C, P) = T.shape[0], samples.valid.shape
    b, g, c = _meeting_blocks(T, T_prim, samples)
    depth = T.new_zeros(B * C * P)
    points = torch.as_tensor(samples.points, dtype=T.dtype, device=T.device)
    valid = torch.as_tensor(samples.valid, device=T.device)
    patch_link = torch.as_tensor(samples.link[samples.patch_primitive], device=T.device)
    sizes = torch.as_tensor(samples.size, dtype=T.dtype, device=T.device)
    kinds = np.asarray(samples.kind)[g.cpu().numpy()]
    for kind in dict.fromkeys(samples.kind):
        sel = torch.as_tensor(kinds == kind, device=T.device)
        if not bool(sel.any()):
            continue
        bk, gk, ck = b[sel], g[sel], c[sel]
        T_c = T[bk, patch_link[ck]]  # (K, 4, 4)
        x = points[ck] @ T_c[:, :3, :3].transpose(1, 2) + T_c[:, None, :3, 3]  # (K, P, 3) object frame
        T_g = T_prim[bk, gk]
        local = (x - T_g[:, None, :3, 3]) @ T_g[:, :3, :3]
        d = torch.relu(-primitive_sdf(kind, sizes[gk], local)) * valid[ck]
        index = ((bk * C + ck)[:, None] * P + torch.arange(P, device=T.device)).reshape(-1)
        depth = depth.scatter_reduce(0, index, d.reshape(-1), reduce="amax", include_self=True)
    return depth.reshape(B, C * P)[:, valid.reshape(-1)]


def self_penetration_energy(pose: HandPose, samples: SelfCollisionPoints) -> torch.Tensor:
    """Sum over sample points of :func:`self_penetration_depth`: (B,) metres (a per-point energy)."""
    return self_penetration_depth(pose, samples).sum(dim=-1)


def self_penetration_max(pose: HandPose, samples: SelfCollisionPoints) -> torch.Tensor:
    """Largest self-penetration depth of each grasp: (B,) metres (a metric)."""
    return self_penetration_depth(pose, samples).amax(dim=-1)


def keypoint_self_penetration(keypoints: torch.Tensor, threshold: float = 0.02) -> torch.Tensor:
    """DexGraspNet ``E_spen = sum_{i != j} relu(threshold - |k_i - k_j|)`` over keypoints (B, K, 3).

    As DexGraspNet computes it: over ORDERED pairs (each unordered pair counts twice), pairs
    closer than 1e-6 m (a point with itself, duplicates) left out. Returns (B,) metres.
    """
    k = batched_points(keypoints, "keypoints")
    threshold = positive(threshold, "threshold")
    diff = k[:, :, None] - k[:, None]
    dist = torch.sqrt((diff * diff).sum(-1) + 1e-26)
    hinge = torch.where(dist < 1e-6, torch.zeros_like(dist), torch.relu(threshold - dist))
    return hinge.sum(dim=(1, 2))

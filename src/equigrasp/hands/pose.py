"""`HandPose`: a hand after one forward-kinematics pass, and what follows from the link poses."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry.primitives import primitive_sdf
from equigrasp.hands.collision import KINDS, Primitive, bounding_radius
from equigrasp.hands.patches import PointPatches
from equigrasp.hands.points import transform_chunks

_CHUNK = 1 << 20  # (grasp, point, primitive) triples per block of the no-grad search
_CULL_SLACK = 1e-4  # m added to culling radii: covers float32 rounding of |p - c|^2


@dataclass(frozen=True)
class PrimitiveGroup:
    """All primitives of one kind: link (G,), size (G, 3), T_link_primitive (G, 4, 4), index (G,)
    into the hand's primitive order, and radius (G,) of the ball about the primitive's origin
    that encloses it."""

    kind: str
    link: torch.Tensor
    size: torch.Tensor
    T_link_primitive: torch.Tensor
    index: torch.Tensor
    radius: torch.Tensor


@dataclass(frozen=True)
class PoseBuffers:
    """Per dtype/device constants of a hand (built once by :class:`HandModel`)."""

    chain: object
    joint_order: torch.Tensor
    frame_index: torch.Tensor
    surface: tuple[torch.Tensor, torch.Tensor, torch.Tensor]
    contacts: tuple[torch.Tensor, torch.Tensor, torch.Tensor]
    tip_link: torch.Tensor
    T_link_tip: torch.Tensor
    primitives: tuple[PrimitiveGroup, ...]


def primitive_groups(primitives: tuple[Primitive, ...], dtype, device) -> tuple[PrimitiveGroup, ...]:
    """Primitives grouped by kind (kinds in :data:`KINDS` order, empty kinds dropped)."""
    groups = []
    for kind in KINDS:
        idx = [i for i, p in enumerate(primitives) if p.kind == kind]
        if idx:
            groups.append(PrimitiveGroup(
                kind=kind,
                link=torch.tensor([primitives[i].link for i in idx], device=device),
                size=torch.tensor(np.stack([primitives[i].size for i in idx]), dtype=dtype, device=device),
                T_link_primitive=torch.tensor(np.stack([primitives[i].T_link_primitive for i in idx]),
                                              dtype=dtype, device=device),
                index=torch.tensor(idx, device=device),
                radius=torch.tensor([bounding_radius(kind, primitives[i].size) for i in idx],
                                    dtype=dtype, device=device)))
    return tuple(groups)


@dataclass(frozen=True)
class HandPose:
    """A batch of posed hands.

    Args:
        links: T_object_link (B, L, 4, 4).
        buffers: the hand's constants in the dtype/device of ``links``.
    """

    links: torch.Tensor
    buffers: PoseBuffers

    def surface_points(self) -> torch.Tensor:
        """(B, P, 3) visual-surface points in the object frame."""
        pts, _, chunk_link = self.buffers.surface
        return transform_chunks(self.links, pts, chunk_link)

    def surface_normals(self) -> torch.Tensor:
        """(B, P, 3) outward unit normals of :meth:`surface_points`."""
        _, normals, chunk_link = self.buffers.surface
        return transform_chunks(self.links, normals, chunk_link, translate=False)

    def contact_candidates(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, C, 3) pad points and (B, C, 3) outward unit normals, object frame."""
        pts, normals, chunk_link = self.buffers.contacts
        return (transform_chunks(self.links, pts, chunk_link),
                transform_chunks(self.links, normals, chunk_link, translate=False))

    def fingertip_frames(self) -> torch.Tensor:
        """(B, F, 4, 4) T_object_fingertip."""
        return self.links[:, self.buffers.tip_link] @ self.buffers.T_link_tip

    def primitive_poses(self) -> torch.Tensor:
        """(B, G, 4, 4) T_object_primitive in the hand's primitive order."""
        n = sum(len(g.index) for g in self.buffers.primitives)
        out = self.links.new_zeros(self.links.shape[0], n, 4, 4)
        for g in self.buffers.primitives:
            out[:, g.index] = self.links[:, g.link] @ g.T_link_primitive
        return out

    def signed_distance(self, points_object: torch.Tensor, max_distance: float | None = None, *,
                        patches: PointPatches | None = None) -> torch.Tensor:
        """(B, N) signed distance (m, negative inside) of points (B, N, 3) to the union of primitives.

        Args:
            points_object: (B, N, 3) in the object frame.
            max_distance: None: exact everywhere. A number: exact wherever the distance is below
                it, ``max_distance`` elsewhere (no gradient there); (point, primitive) pairs
                whose bounding-ball bound already reaches it are skipped, so small values
                (penetration terms: 0 or a few mm) are much cheaper.
            patches: when every grasp queries the same cloud, its :class:`PointPatches`
                (``points_object[b]`` must equal ``patches.points`` for every b); far pairs are
                then skipped a patch at a time (same values, several times faster).

        The minimum and its primitive are found without autograd; if a gradient is needed, the
        nearest primitive of each point is evaluated again with autograd, so gradients (to the
        points and, through the link poses, to rotation, translation and joints) are those of
        the exact minimum.
        """
        _check_points(points_object, self.links)
        if max_distance is not None and not math.isfinite(max_distance):
            raise InvalidInputError(f"max_distance must be a finite number of metres or None, got {max_distance}")
        if patches is not None:
            _check_patches(patches, points_object, max_distance)
        T = self.primitive_poses()  # (B, G, 4, 4), with autograd if the links carry it
        with torch.no_grad():
            if patches is not None:
                values, nearest = _nearest_patches(self.buffers.primitives, T.detach(), patches, float(max_distance),
                                                   self.links[:, 0, :3, 3].detach())
            elif max_distance is None:
                values, nearest = _nearest_dense(self.buffers.primitives, T.detach(), points_object.detach())
            else:
                values, nearest = _nearest_culled(self.buffers.primitives, T.detach(), points_object.detach(),
                                                  float(max_distance), self.links[:, 0, :3, 3].detach())
        if not torch.is_grad_enabled() or not (points_object.requires_grad or T.requires_grad):
            return values
        return _reevaluate(self.buffers.primitives, T, points_object, values, nearest)

    def primitive_signed_distance(self, points_object: torch.Tensor) -> torch.Tensor:
        """(B, G, N) signed distance of points (B, N, 3) to each primitive (hand's primitive order).

        Dense evaluation (with autograd it takes memory B x G x N x 3 several times over);
        prefer :meth:`signed_distance` for the union.
        """
        _check_points(points_object, self.links)
        T = self.primitive_poses()
        out = points_object.new_empty(points_object.shape[0], T.shape[1], points_object.shape[1])
        if not torch.is_grad_enabled() or not (points_object.requires_grad or T.requires_grad):
            for g in self.buffers.primitives:  # the no-grad kernels: same values, far less memory
                local = _group_local(T[:, g.index], points_object)
                size = tuple(g.size[:, i, None] for i in range(3))
                out.index_copy_(1, g.index, lean_sdf(g.kind, local[:, 0], local[:, 1], local[:, 2], size))
            return out
        for g in self.buffers.primitives:
            R, t = T[:, g.index, :3, :3], T[:, g.index, :3, 3]
            # p_primitive = R^T (p - t), without forming the (B, G, N, 3) difference first
            local = torch.einsum("bnj,bgji->bgni", points_object, R) - torch.einsum("bgj,bgji->bgi", t, R)[:, :, None]
            out = out.index_copy(1, g.index, primitive_sdf(g.kind, g.size, local))
        return out

    def link_signed_distance(self, points_object: torch.Tensor) -> torch.Tensor:
        """(B, L, N) signed distance of points (B, N, 3) to each link's primitives (+inf if none)."""
        b, n = points_object.shape[:2]
        per_primitive = self.primitive_signed_distance(points_object)  # (B, G, N)
        link = torch.empty(per_primitive.shape[1], dtype=torch.long, device=points_object.device)
        for g in self.buffers.primitives:
            link[g.index] = g.link
        out = points_object.new_full((b, self.links.shape[1], n), float("inf"))
        return out.scatter_reduce(1, link[None, :, None].expand_as(per_primitive), per_primitive, reduce="amin")


def _check_points(points: torch.Tensor, links: torch.Tensor) -> None:
    if not isinstance(points, torch.Tensor) or points.dim() != 3 or points.shape[-1] != 3 \
            or points.shape[0] != links.shape[0]:
        raise InvalidInputError(f"points must be a (B, N, 3) tensor with B = {links.shape[0]} (one row of "
                                f"points per posed hand), got {tuple(getattr(points, 'shape', ()))}")
    if points.dtype != links.dtype or points.device != links.device:
        raise InvalidInputError(f"points must match the pose's dtype and device ({links.dtype}, {links.device}); "
                                f"got {points.dtype}, {points.device}: call .to(...) first")


def lean_sdf(kind: str, x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, size: tuple) -> torch.Tensor:
    """Signed distance of points with primitive-frame coordinates ``x, y, z`` (same shape, any);
    ``size`` is the primitive's MuJoCo size as three tensors that broadcast against them.

    No-grad kernels on contiguous coordinate arrays (they overwrite ``x, y, z``); same values as
    :func:`equigrasp.geometry.primitives.primitive_sdf`.
    """
    if kind == "sphere":
        return (x * x).addcmul_(y, y).addcmul_(z, z).sqrt_().sub_(size[0])
    if kind == "capsule":
        w = z.sub_(torch.clamp(z, min=-size[1], max=size[1]))
        return (x * x).addcmul_(y, y).addcmul_(w, w).sqrt_().sub_(size[0])
    if kind == "box":
        qx, qy, qz = x.abs_().sub_(size[0]), y.abs_().sub_(size[1]), z.abs_().sub_(size[2])
        inside = torch.maximum(torch.maximum(qx, qy), qz).clamp_max_(0.0)
        qx, qy, qz = qx.clamp_min_(0.0), qy.clamp_min_(0.0), qz.clamp_min_(0.0)
        return (qx * qx).addcmul_(qy, qy).addcmul_(qz, qz).sqrt_().add_(inside)
    if kind == "cylinder":
        radial = (x * x).addcmul_(y, y).sqrt_().sub_(size[0])
        axial = z.abs_().sub_(size[1])
        inside = torch.maximum(radial, axial).clamp_max_(0.0)
        return torch.hypot(radial.clamp_min_(0.0), axial.clamp_min_(0.0)).add_(inside)
    sx, sy, sz, x, y, z = torch.broadcast_tensors(*size, x, y, z)
    return primitive_sdf(kind, torch.stack([sx, sy, sz], -1), torch.stack([x, y, z], -1)[..., None, :])[..., 0]


def _group_local(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """(b, 3, G, N) primitive-frame coordinates R^T (p - t) of points (b, N, 3), T (b, G, 4, 4)."""
    b, G = T.shape[:2]
    A = T[..., :3, :3].permute(0, 3, 1, 2).reshape(b, 3 * G, 3)  # [b, (i, g), j] = R[b, g, j, i]
    offset = -(A * T[..., :3, 3].repeat(1, 3, 1)).sum(-1, keepdim=True)  # (b, 3G, 1)
    return torch.baddbmm(offset, A, points.transpose(1, 2)).view(b, 3, G, -1)


def _nearest_dense(groups, T: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, N) exact minimum over all primitives and (B, N) index of the nearest primitive."""
    b, n = points.shape[:2]
    best = points.new_full((b, n), float("inf"))
    nearest = torch.zeros(b, n, dtype=torch.long, device=points.device)
    for g in groups:
        G = len(g.index)
        size = tuple(g.size[:, i, None] for i in range(3))  # (G, 1) each
        step = max(1, _CHUNK // max(1, n * G))
        for s in range(0, b, step):
            local = _group_local(T[s:s + step, g.index], points[s:s + step])
            value, k = lean_sdf(g.kind, local[:, 0], local[:, 1], local[:, 2], size).min(dim=1)  # (b', N)
            better = value < best[s:s + step]
            best[s:s + step] = torch.where(better, value, best[s:s + step])
            nearest[s:s + step] = torch.where(better, g.index[k], nearest[s:s + step])
    return best, nearest


def _nearest_culled(groups, T: torch.Tensor, points: torch.Tensor, max_distance: float,
                    origin: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Like :func:`_nearest_dense`, clamped at ``max_distance`` (nearest -1 there), evaluating only
    (point, primitive) pairs with |p - c| - radius < max_distance (c: primitive origin)."""
    b, n = points.shape[:2]
    best = points.new_full((b * n,), max_distance)
    nearest = torch.full((b * n,), -1, dtype=torch.long, device=points.device)
    p = points - origin[:, None]  # near the hand: small coordinates keep |p - c|^2 accurate
    minus_p2 = -p.square().sum(-1, keepdim=True)  # (B, N, 1)
    p_flat = p.reshape(-1, 3)
    for g in groups:
        G = len(g.index)
        reach2 = (g.radius + max_distance + _CULL_SLACK).clamp_min(0.0).square()  # (G,)
        R, c = T[:, g.index, :3, :3], T[:, g.index, :3, 3] - origin[:, None]
        # |p - c|^2 < reach^2  <=>  |c|^2 - reach^2 - 2 p.c < -|p|^2
        bias = (c.square().sum(-1) - reach2)[:, None]  # (B, 1, G)
        R_flat, c_flat = R.reshape(-1, 3, 3), c.reshape(-1, 3)
        step = max(1, _CHUNK // max(1, n * G))
        for s in range(0, b, step):
            e = slice(s, s + step)
            close = torch.baddbmm(bias[e], p[e], c[e].transpose(1, 2), alpha=-2.0) < minus_p2[e]
            bb, nn, kk = torch.nonzero(close, as_tuple=True)
            if bb.numel() == 0:
                continue
            flat, pair = (bb + s) * n + nn, (bb + s) * G + kk
            d = p_flat.index_select(0, flat) - c_flat.index_select(0, pair)
            Rk = R_flat.index_select(0, pair)  # (K, 3, 3); local = R^T d
            local = [(Rk[:, :, i] * d).sum(-1) for i in range(3)]
            size = g.size.index_select(0, kk)
            value = lean_sdf(g.kind, *local, (size[:, 0], size[:, 1], size[:, 2]))
            best.scatter_reduce_(0, flat, value, reduce="amin")
            won = value <= best.index_select(0, flat)
            nearest[flat[won]] = g.index[kk[won]]
    nearest = torch.where(best < max_distance, nearest, -1)
    return best.view(b, n), nearest.view(b, n)


def _check_patches(patches: PointPatches, points: torch.Tensor, max_distance: float | None) -> None:
    if max_distance is None:
        raise InvalidInputError("patches need a max_distance (the culling bound); pass e.g. max_distance=0.0")
    shared = (points.stride(0) == 0 and points.stride()[1:] == patches.points.stride()  # patches.points, expanded
              and points.dtype == patches.points.dtype and points.data_ptr() == patches.points.data_ptr())
    if points.shape[1] != len(patches) or patches.points.device != points.device or not (shared or torch.equal(
            points, patches.points.to(points.dtype)[None].expand_as(points))):
        raise InvalidInputError(f"with patches, every row of points_object must be the patches' own {len(patches)} "
                                f"points (got {points.shape[1]} points that differ, or another device); build "
                                "PointPatches from the cloud you query")


def _nearest_patches(groups, T: torch.Tensor, patches: PointPatches, max_distance: float,
                     origin: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Like :func:`_nearest_culled` for one cloud shared by all B grasps: (patch, primitive) pairs
    whose balls are farther apart than ``max_distance`` are skipped whole (a point within
    ``max_distance`` of a primitive lies within ``patch radius + primitive radius +
    max_distance`` of the patch centre to primitive origin distance). Distances are taken
    relative to each hand's ``origin`` (B, 3), so float32 rounding stays small far from 0."""
    b, n = T.shape[0], len(patches)
    best = T.new_full((b * n,), max_distance)
    nearest = torch.full((b * n,), -1, dtype=torch.long, device=T.device)
    patch_points = patches.patch_points.to(T.dtype)  # (C, P, 3)
    center = patches.center.to(T.dtype)[None] - origin[:, None]  # (B, C, 3)
    center2 = center.square().sum(-1)[:, :, None]  # (B, C, 1)
    for g in groups:
        G = len(g.index)
        R, c = T[:, g.index, :3, :3], T[:, g.index, :3, 3]  # (B, G, 3, 3), (B, G, 3)
        reach = (patches.radius.to(T.dtype)[:, None] + (g.radius + max_distance + _CULL_SLACK)[None]).clamp_min(0.0)
        c_rel = c - origin[:, None]
        # |centre - c|^2 = |centre|^2 + |c|^2 - 2 centre.c, as one batched matmul: (B, C, G)
        gap2 = torch.baddbmm(center2 + c_rel.square().sum(-1)[:, None], center, c_rel.transpose(1, 2), alpha=-2.0)
        bb, cc, kk = torch.nonzero(gap2 < reach.square()[None], as_tuple=True)
        if bb.numel() == 0:
            continue
        member = patches.member.index_select(0, cc)  # (K, P)
        pair = bb * G + kk
        t = c.reshape(-1, 3).index_select(0, pair)[:, None]  # (K, 1, 3)
        Rk = R.reshape(-1, 3, 3).index_select(0, pair)  # (K, 3, 3)
        local = torch.bmm(patch_points.index_select(0, cc) - t, Rk)  # R^T (p - t) as rows: (K, P, 3)
        x, y, z = local.permute(2, 0, 1).contiguous()
        size = g.size.index_select(0, kk)[:, None]  # (K, 1, 3)
        value = lean_sdf(g.kind, x, y, z, (size[..., 0], size[..., 1], size[..., 2]))
        value = value.masked_fill(~patches.valid.index_select(0, cc), float("inf"))
        flat = (bb[:, None] * n + member).reshape(-1)
        value = value.reshape(-1)
        best.scatter_reduce_(0, flat, value, reduce="amin")
        won = value <= best.index_select(0, flat)
        nearest[flat[won]] = g.index[kk[:, None].expand_as(member).reshape(-1)[won]]
    nearest = torch.where(best < max_distance, nearest, -1)
    return best.view(b, n), nearest.view(b, n)


def _reevaluate(groups, T: torch.Tensor, points: torch.Tensor, values: torch.Tensor,
                nearest: torch.Tensor) -> torch.Tensor:
    """``values`` (B, N) with every point that has a nearest primitive (index >= 0) replaced by its
    autograd-tracked distance to that primitive."""
    b, n = points.shape[:2]
    G = T.shape[1]
    out, flat_nearest = values.reshape(-1), nearest.reshape(-1)
    T_flat, p_flat = T.reshape(b * G, 4, 4), points.reshape(b * n, 3)
    for g in groups:
        member = torch.zeros(G, dtype=torch.bool, device=points.device)
        member[g.index] = True
        # (even when empty, the index_put below ties the result to the autograd graph)
        (flat,) = torch.nonzero((flat_nearest >= 0) & member[flat_nearest.clamp_min(0)], as_tuple=True)
        gg = flat_nearest.index_select(0, flat)
        T_near = T_flat.index_select(0, torch.div(flat, n, rounding_mode="floor") * G + gg)  # (M, 4, 4)
        local = (p_flat.index_select(0, flat) - T_near[:, :3, 3])[:, None, :] @ T_near[:, :3, :3]  # R^T (p - t)
        size = g.size[torch.searchsorted(g.index, gg)]
        out = out.index_put((flat,), primitive_sdf(g.kind, size, local)[:, 0])
    return out.view(b, n)

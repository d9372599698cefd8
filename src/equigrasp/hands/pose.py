"""`HandPose`: a hand after one forward-kinematics pass, and what follows from the link poses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from equigrasp.hands.collision import KINDS, Primitive
from equigrasp.hands.points import transform_chunks
from equigrasp.geometry.primitives import primitive_sdf


@dataclass(frozen=True)
class PrimitiveGroup:
    """All primitives of one kind: link (G,), size (G, 3), T_link_primitive (G, 4, 4), index (G,)."""

    kind: str
    link: torch.Tensor
    size: torch.Tensor
    T_link_primitive: torch.Tensor
    index: torch.Tensor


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
                index=torch.tensor(idx, device=device)))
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

    def signed_distance(self, points_object: torch.Tensor) -> torch.Tensor:
        """(B, N) signed distance (negative inside) of points (B, N, 3) to the union of primitives."""
        return torch.stack([d.amin(dim=1) for _, d in self._group_distances(points_object)]).amin(dim=0)

    def link_signed_distance(self, points_object: torch.Tensor) -> torch.Tensor:
        """(B, L, N) signed distance of points (B, N, 3) to each link's primitives (+inf if none)."""
        b, n = points_object.shape[:2]
        out = points_object.new_full((b, self.links.shape[1], n), float("inf"))
        for g, d in self._group_distances(points_object):
            for k in range(len(g.link)):
                link = int(g.link[k])
                out[:, link] = torch.minimum(out[:, link], d[:, k])
        return out

    def _group_distances(self, points_object: torch.Tensor):
        """Yield (group, (B, G, N) signed distances) for each primitive kind."""
        for g in self.buffers.primitives:
            T = self.links[:, g.link] @ g.T_link_primitive  # (B, G, 4, 4)
            R, t = T[..., :3, :3], T[..., :3, 3]
            # p_primitive = R^T (p - t), without forming the (B, G, N, 3) difference first
            local = torch.einsum("bnj,bgji->bgni", points_object, R) - torch.einsum("bgj,bgji->bgi", t, R)[:, :, None]
            yield g, primitive_sdf(g.kind, g.size, local)

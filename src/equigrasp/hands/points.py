"""Points fixed on a hand's links: the surface sample and the contact candidates.

Points are stored in chunks of equal size, each chunk on one link, so moving them with the
links is one batched product (no per-point gather of 4x4 transforms):
``p_object[b, c, n] = R_object_link[b, link(c)] @ x_link[c, n] + t_object_link[b, link(c)]``.

Surface rule: the exposed visual surface of every link is sampled (fixed seed, area-uniform;
see :mod:`equigrasp.hands.meshes`) and thinned by farthest-point sampling to a count that
splits the hand's budget in proportion to exposed visual area (times an optional per-link
weight), rounded to whole chunks, at least one chunk a link.

Contact-candidate rule: contacts lie on the collision surface, the surface that the hand SDF
and the simulation see. The exposed visual-surface samples of each declared contact link are
projected onto the surface of the union of that link's collision primitives (Newton steps on
its SDF, :func:`~equigrasp.hands.collision.project_onto_union`), and their normals become the
SDF gradient there. A projected point is kept if it converged onto that surface, is not on an
edge, corner or crease (the gradient 10 um inside and outside equals its normal), lies outside
every other link's primitives in the canonical open pose (not on a face hidden inside a
neighbour) and its normal lies within ``PAD_CONE_DEG`` of the link's declared pad direction
(the palmar side); the kept points are thinned by farthest-point sampling to the declared count.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.hands.collision import Primitive, project_onto_union, union_distance
from equigrasp.hands.meshes import (
    LinkSamples,
    dense_samples,
    exposed,
    thin,
    visual_meshes,
)
from equigrasp.hands.spec import ContactLink

SURFACE_CHUNK = 32
CONTACT_CHUNK = 8
PAD_CONE_DEG = 50.0
_DENSE = 4000  # dense samples per link before the exposure test and thinning
_ON_SURFACE = 1e-9  # m: a projected contact candidate this close to the collision surface is on it
_NORMAL_PROBE = 1e-5  # m: the SDF gradient this far inside and outside must equal the normal


@dataclass(frozen=True)
class LinkPoints:
    """Points (C, n, 3) and unit normals (C, n, 3) in link frames; chunk c lies on link ``chunk_link[c]``."""

    points: np.ndarray
    normals: np.ndarray
    chunk_link: np.ndarray

    @property
    def link_index(self) -> np.ndarray:
        """(P,) link index of each point, in the flattened order of :meth:`transform`."""
        return np.repeat(self.chunk_link, self.points.shape[1])

    def tensors(self, dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, ...]:
        return (torch.as_tensor(self.points, dtype=dtype, device=device),
                torch.as_tensor(self.normals, dtype=dtype, device=device),
                torch.as_tensor(self.chunk_link, dtype=torch.long, device=device))


def transform_chunks(T_object_link: torch.Tensor, points: torch.Tensor, chunk_link: torch.Tensor,
                     translate: bool = True) -> torch.Tensor:
    """Move chunked link-frame points into the object frame.

    Args:
        T_object_link: (B, L, 4, 4).
        points: (C, n, 3) in link frames.
        chunk_link: (C,) link index of each chunk.
        translate: False for directions (normals): rotation only.

    Returns:
        (B, C * n, 3) in the object frame.
    """
    T = T_object_link[:, chunk_link]  # (B, C, 4, 4)
    b, c, n = T.shape[0], points.shape[0], points.shape[1]
    # One (n, 3) @ (3, 3B) product per chunk: far faster on a CPU than a (B, C, n) einsum.
    R = T[..., :3, :3].permute(1, 3, 0, 2).reshape(c, 3, b * 3)  # [c, j, (b, i)] = R[b, c, i, j]
    if translate:
        moved = torch.baddbmm(T[..., :3, 3].permute(1, 0, 2).reshape(c, 1, b * 3), points, R)
    else:
        moved = torch.bmm(points, R)
    return moved.reshape(c, n, b, 3).permute(2, 0, 1, 3).reshape(b, c * n, 3)


def _chunked(parts: list[tuple[int, np.ndarray, np.ndarray]], chunk: int) -> LinkPoints:
    points, normals, links = [], [], []
    for link, p, n in parts:
        k = len(p) // chunk
        points.append(p[:k * chunk].reshape(k, chunk, 3))
        normals.append(n[:k * chunk].reshape(k, chunk, 3))
        links += [link] * k
    return LinkPoints(np.concatenate(points), np.concatenate(normals), np.asarray(links, np.int64))


def chunk_counts(weights: list[float], total: int, chunk: int) -> list[int]:
    """Chunks per link: ``total`` points split by weight, whole chunks, at least one each."""
    n_chunks = max(total // chunk, len(weights))
    share = np.asarray(weights, float) / max(float(sum(weights)), 1e-12) * n_chunks
    counts = np.maximum(np.floor(share).astype(int), 1)
    while counts.sum() > n_chunks:
        counts[int(np.argmax(np.where(counts > 1, counts - share, -np.inf)))] -= 1
    while counts.sum() < n_chunks:
        counts[int(np.argmax(share - counts))] += 1
    return counts.tolist()


def link_samples(model: mujoco.MjModel, bodies: list[int], seed: int = 0) -> dict[int, LinkSamples]:
    """Body id -> fixed-seed sample of the exposed part of its visual mesh (see :mod:`meshes`).

    ``area`` is the exposed area (visual area times the exposed fraction of the sample).
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    meshes = visual_meshes(model, bodies)
    found = {}
    for b in bodies:
        if b in meshes:
            s = dense_samples(b, meshes[b], _DENSE, seed + b)
            keep = exposed(model, data, b, s.points, s.normals)
            found[b] = LinkSamples(b, s.area * float(keep.mean()), s.points[keep], s.normals[keep])
    return found


def surface_points(samples: dict[int, LinkSamples], link_of_body: dict[int, int], total: int,
                   weights: dict[int, float]) -> LinkPoints:
    """The surface sample (see the module rule); ``weights`` scale a link's exposed area."""
    bodies = sorted(samples)
    area = [samples[b].area * weights.get(b, 1.0) for b in bodies]
    counts = chunk_counts(area, total, SURFACE_CHUNK)
    parts = []
    for b, k in zip(bodies, counts):
        p, n = thin(samples[b], k * SURFACE_CHUNK)
        parts.append((link_of_body[b], p, n))
    return _chunked(parts, SURFACE_CHUNK)


def contact_candidates(samples: dict[int, LinkSamples], body_of_name: dict[str, int],
                       link_of_body: dict[int, int], contacts: tuple[ContactLink, ...],
                       primitives: tuple[Primitive, ...], T_root_link_open: np.ndarray) -> LinkPoints:
    """Pad points of the declared contact links (see the module rule), in their declared order.

    Args:
        primitives: the hand's collision primitives (links index the hand's links).
        T_root_link_open: (L, 4, 4) link poses in the canonical open pose.
    """
    cos_cone = np.cos(np.deg2rad(PAD_CONE_DEG))
    T_root_primitive = [T_root_link_open[p.link] @ p.T_link_primitive for p in primitives]
    parts = []
    for c in contacts:
        if c.link not in body_of_name or body_of_name[c.link] not in samples:
            raise InvalidInputError(f"contact link {c.link!r} has no visual mesh in this hand")
        if c.count % CONTACT_CHUNK:
            raise InvalidInputError(f"contact link {c.link!r}: count must be a multiple of {CONTACT_CHUNK}")
        s, link = samples[body_of_name[c.link]], link_of_body[body_of_name[c.link]]
        own = [p for p in primitives if p.link == link]
        if not own:
            raise InvalidInputError(f"contact link {c.link!r} has no collision geometry to put contacts on")
        points, normals, on_surface = _onto_collision_surface(own, s.points)
        others = [k for k, p in enumerate(primitives) if p.link != link]
        outside = np.ones(len(points), dtype=bool)
        if others:  # not on a face hidden inside another link (open pose)
            T = T_root_link_open[link]
            d, _ = union_distance([primitives[k] for k in others], [T_root_primitive[k] for k in others],
                                  points @ T[:3, :3].T + T[:3, 3])
            outside = d >= 0.0
        direction = np.asarray(c.pad_direction, float) / np.linalg.norm(c.pad_direction)
        mask = on_surface & outside & (normals @ direction >= cos_cone)
        if mask.sum() < c.count:
            raise InvalidInputError(f"contact link {c.link!r}: only {mask.sum()} pad points on its collision surface")
        p, n = thin(LinkSamples(s.link, s.area, points, normals), c.count, mask)
        parts.append((link, p, n))
    return _chunked(parts, CONTACT_CHUNK)


def _onto_collision_surface(primitives: list[Primitive], points: np.ndarray) -> tuple[np.ndarray, ...]:
    """Project link-frame ``points`` (N, 3) onto the union of one link's ``primitives``.

    Returns:
        points (N, 3), normals = SDF gradient (N, 3), and (N,) True where the point converged
        onto the surface and is off edges, corners and creases (the gradient just inside and
        just outside equals its normal).
    """
    T = [p.T_link_primitive for p in primitives]
    points, normals, residual = project_onto_union(primitives, T, points)
    ok = np.abs(residual) < _ON_SURFACE
    for side in (-_NORMAL_PROBE, _NORMAL_PROBE):
        _, grad = union_distance(primitives, T, points + side * normals)
        ok &= np.einsum("ij,ij->i", grad, normals) > 1.0 - 1e-9
    return points, normals, ok

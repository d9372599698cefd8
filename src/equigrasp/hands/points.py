"""Points fixed on a hand's links: the surface sample and the contact candidates.

Points are stored in chunks of equal size, each chunk on one link, so moving them with the
links is one batched product (no per-point gather of 4x4 transforms):
``p_object[b, c, n] = R_object_link[b, link(c)] @ x_link[c, n] + t_object_link[b, link(c)]``.

Surface rule: the exposed visual surface of every link is sampled (fixed seed, area-uniform;
see :mod:`equigrasp.hands.meshes`) and thinned by farthest-point sampling to a count that
splits the hand's budget in proportion to exposed visual area (times an optional per-link
weight), rounded to whole chunks, at least one chunk a link.

Contact-candidate rule: on each declared contact link, keep the exposed visual-surface samples whose
outward normal lies within ``PAD_CONE_DEG`` of the link's declared pad direction (the palmar
side), then thin them by farthest-point sampling to the declared count.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.hands.meshes import LinkSamples, dense_samples, exposed, thin, visual_meshes
from equigrasp.hands.spec import ContactLink

SURFACE_CHUNK = 32
CONTACT_CHUNK = 8
PAD_CONE_DEG = 50.0
_DENSE = 4000  # dense samples per link before the exposure test and thinning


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
                       link_of_body: dict[int, int], contacts: tuple[ContactLink, ...]) -> LinkPoints:
    """Pad points of the declared contact links (see the module rule), in their declared order."""
    cos_cone = np.cos(np.deg2rad(PAD_CONE_DEG))
    parts = []
    for c in contacts:
        if c.link not in body_of_name or body_of_name[c.link] not in samples:
            raise InvalidInputError(f"contact link {c.link!r} has no visual mesh in this hand")
        if c.count % CONTACT_CHUNK:
            raise InvalidInputError(f"contact link {c.link!r}: count must be a multiple of {CONTACT_CHUNK}")
        s = samples[body_of_name[c.link]]
        direction = np.asarray(c.pad_direction, float) / np.linalg.norm(c.pad_direction)
        mask = s.normals @ direction >= cos_cone
        if mask.sum() < c.count:
            raise InvalidInputError(f"contact link {c.link!r}: only {mask.sum()} pad samples")
        p, n = thin(s, c.count, mask)
        parts.append((link_of_body[body_of_name[c.link]], p, n))
    return _chunked(parts, CONTACT_CHUNK)

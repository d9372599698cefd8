"""Equivolumetric SO(3) grid of Implicit-PDF (Murphy et al. 2021) from HEALPix and a tilt circle.

Level ``L`` takes the ``12 * 4^L`` HEALPix pixel centres (nested scheme, ``nside = 2^L``) as
directions ``n`` of the rotated z axis and ``6 * 2^L`` tilts ``psi_j = 2 pi j / (6 * 2^L)`` about it:

    R = M(n) @ Rz(psi_j),      M(n) = Rz(phi) Ry(theta) Rz(-phi)

(``M(n)`` is the smallest rotation taking ``e_z`` to ``n``), ``N = 72 * 8^L`` rotations
(4,608 at L=2, 36,864 at L=3, 294,912 at L=4), ordered pixel-major, tilt-minor. In the Hopf
coordinates ``(n, psi)`` the Haar measure is area on S^2 times d psi, so the cells
``{M(n') Rz(psi) : n' in pixel, |psi - psi_j| <= pi / (6 * 2^L)}`` all have the same volume.
IPDF's own code composes the same two factors with another Euler order; the set differs by a
per-pixel tilt offset and is equally equivolumetric.

Volumes follow IPDF: SO(3) has volume ``pi^2`` (the unit-quaternion hemisphere), so a uniform
density is ``1 / pi^2`` and each cell has :func:`cell_volume` ``= pi^2 / N``.

Covering radius (every rotation lies within it of some grid rotation, in rotation angle): with
``c`` the centre of the pixel holding ``R e_z``, the minimal rotation taking ``R e_z`` to ``c``
moves ``R`` by ``angle(R e_z, c)`` onto the fibre of ``c``, where the tilts are ``2 pi / (6 * 2^L)``
apart; so the radius is at most ``r_S2 + pi / (6 * 2^L)``, with ``r_S2`` the largest distance from a
pixel centre to its own pixel's boundary (computed on the exact HEALPix boundary curves).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch

from equigrasp.errors import InvalidInputError, require_int

MAX_LEVEL = 5
SO3_VOLUME = math.pi**2
_JRLL = np.array([2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4])
_JPLL = np.array([1, 3, 5, 7, 0, 2, 4, 6, 1, 3, 5, 7])


def _compress_bits(v: np.ndarray) -> np.ndarray:
    """Keep the even bits of ``v`` packed together (de-interleave a Morton code)."""
    v = v & 0x5555555555555555
    v = (v | (v >> 1)) & 0x3333333333333333
    v = (v | (v >> 2)) & 0x0F0F0F0F0F0F0F0F
    v = (v | (v >> 4)) & 0x00FF00FF00FF00FF
    v = (v | (v >> 8)) & 0x0000FFFF0000FFFF
    return (v | (v >> 16)) & 0x00000000FFFFFFFF


def _face_xy_to_ang(face: np.ndarray, x: np.ndarray, y: np.ndarray, nside: int) -> tuple[np.ndarray, np.ndarray]:
    """HEALPix projection: continuous face coordinates ``x, y in [0, nside]`` -> ``(theta, phi)``.

    Pixel ``(ix, iy)`` of a face covers ``[ix, ix + 1] x [iy, iy + 1]``; its centre is at ``+0.5``.
    """
    ring = _JRLL[face] * nside - x - y  # ring index, 0 at the north pole, 4 nside at the south pole
    north, south = ring < nside, ring > 3 * nside
    nr = np.where(north, ring, np.where(south, 4 * nside - ring, nside)).astype(np.float64)
    polar_gap = nr * nr / (3.0 * nside * nside)  # 1 - |z| in the polar caps
    theta_eq = np.arccos(np.clip((2 * nside - ring) * 2.0 / (3.0 * nside), -1.0, 1.0))
    theta_cap = 2.0 * np.arcsin(np.sqrt(0.5 * polar_gap))
    theta = np.where(north, theta_cap, np.where(south, math.pi - theta_cap, theta_eq))
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(nr > 0, 0.25 * math.pi * (_JPLL[face] + (x - y) / nr), 0.0)
    return theta, np.mod(phi, 2.0 * math.pi)


def _check_nside(nside: int) -> int:
    if nside < 1 or nside & (nside - 1):
        raise InvalidInputError(f"nside must be a power of 2 (1, 2, 4, ...), got {nside}; use nside = 2**level")
    return int(math.log2(nside))


def healpix_pix2ang_nested(nside: int, ipix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """HEALPix nested ``pix2ang``: pixel indices -> ``(theta colatitude, phi longitude in [0, 2 pi))``.

    Same convention as ``healpy.pix2ang(nside, ipix, nest=True)``.
    """
    _check_nside(nside)
    ipix = np.asarray(ipix, dtype=np.int64)
    npix = 12 * nside * nside
    if ipix.size and (ipix.min() < 0 or ipix.max() >= npix):
        raise InvalidInputError(
            f"ipix must lie in [0, {npix}) for nside={nside}; got range [{ipix.min()}, {ipix.max()}]"
        )
    face, sub = np.divmod(ipix, nside * nside)
    ix, iy = _compress_bits(sub), _compress_bits(sub >> 1)
    return _face_xy_to_ang(face, ix + 0.5, iy + 0.5, nside)


def _unit_vectors(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([c, -s, o, s, c, o, o, o, i], -1).reshape(*a.shape, 3, 3)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([c, o, s, o, i, o, -s, o, c], -1).reshape(*a.shape, 3, 3)


def _check_level(level: int) -> None:
    require_int(level, "level (N = 72 * 8^level)", 0, MAX_LEVEL)


def grid_size(level: int) -> int:
    """Number of rotations at ``level``: ``72 * 8^level``."""
    _check_level(level)
    return 72 * 8**level


@functools.lru_cache(maxsize=None)
def _grid_numpy(level: int) -> np.ndarray:
    nside = 2**level
    theta, phi = healpix_pix2ang_nested(nside, np.arange(12 * nside * nside))
    M = _rz(phi) @ _ry(theta) @ _rz(-phi)  # (P, 3, 3)
    tilts = _rz(2.0 * math.pi * np.arange(6 * nside) / (6 * nside))  # (T, 3, 3)
    grid = (M[:, None] @ tilts[None]).reshape(-1, 3, 3)
    grid.flags.writeable = False
    return grid


def so3_grid(level: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The IPDF grid at ``level``: ``(72 * 8^level, 3, 3)`` rotations (a fresh copy; built once per level)."""
    _check_level(level)
    return torch.tensor(_grid_numpy(level), dtype=dtype)


def cell_volume(num_rotations: int) -> float:
    """Volume of one cell, ``pi^2 / N`` (IPDF's normalisation of SO(3) to volume ``pi^2``)."""
    if num_rotations < 1:
        raise InvalidInputError(f"num_rotations must be >= 1, got {num_rotations}")
    return SO3_VOLUME / num_rotations


@functools.lru_cache(maxsize=None)
def healpix_max_pixel_radius(nside: int, samples_per_edge: int = 64) -> float:
    """Largest angle from a HEALPix pixel centre to a point of its own pixel (on its boundary curves)."""
    _check_nside(nside)
    npix = 12 * nside * nside
    ipix = np.arange(npix)
    face, sub = np.divmod(ipix, nside * nside)
    ix, iy = _compress_bits(sub).astype(np.float64), _compress_bits(sub >> 1).astype(np.float64)
    centre = _unit_vectors(*_face_xy_to_ang(face, ix + 0.5, iy + 0.5, nside))
    s = np.linspace(0.0, 1.0, samples_per_edge + 1)
    zeros, ones = np.zeros_like(s), np.ones_like(s)
    edges = [(s, zeros), (s, ones), (zeros, s), (ones, s)]  # offsets inside the pixel square
    worst = 0.0
    for dx, dy in edges:
        theta, phi = _face_xy_to_ang(face[:, None], ix[:, None] + dx, iy[:, None] + dy, nside)
        cos = np.einsum("pk,pek->pe", centre, _unit_vectors(theta, phi))
        worst = max(worst, float(np.arccos(np.clip(cos.min(), -1.0, 1.0))))
    return worst


def covering_radius(level: int) -> float:
    """Radius (rotation angle, rad) within which every rotation has a grid rotation at ``level``.

    ``healpix_max_pixel_radius(2^level) + pi / (6 * 2^level)``; see the module docstring.
    """
    _check_level(level)
    return healpix_max_pixel_radius(2**level) + math.pi / (6 * 2**level)

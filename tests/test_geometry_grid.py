"""IPDF SO(3) grid: HEALPix against healpy, sizes, covering radius, equal cell volumes."""

import math

import numpy as np
import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.geometry import cell_volume, covering_radius, grid_size, random_rotation, so3_grid
from equigrasp.geometry.rotation_grid import healpix_max_pixel_radius, healpix_pix2ang_nested

F64 = torch.float64


@pytest.mark.parametrize("nside", [1, 2, 4, 8, 16, 32])
def test_pix2ang_nested_matches_healpy(nside):
    healpy = pytest.importorskip("healpy")
    ipix = np.arange(12 * nside * nside)
    theta, phi = healpix_pix2ang_nested(nside, ipix)
    theta_ref, phi_ref = healpy.pix2ang(nside, ipix, nest=True)
    assert np.abs(theta - theta_ref).max() < 1e-13
    assert np.abs(np.angle(np.exp(1j * (phi - phi_ref)))).max() < 1e-13
    assert np.all((phi >= 0) & (phi < 2 * math.pi))
    assert healpix_max_pixel_radius(nside) == pytest.approx(healpy.max_pixrad(nside), rel=1e-9)


@pytest.mark.parametrize("level,n", [(0, 72), (1, 576), (2, 4608), (3, 36864), (4, 294912)])
def test_grid_sizes_and_rotations(level, n):
    grid = so3_grid(level, F64)
    assert grid.shape == (n, 3, 3) and grid_size(level) == n
    eye = torch.eye(3, dtype=F64)
    assert (grid.transpose(-1, -2) @ grid - eye).abs().max() < 1e-13
    assert (torch.det(grid) - 1).abs().max() < 1e-13
    assert cell_volume(n) == pytest.approx(math.pi**2 / n)


def test_grid_rotations_are_distinct_and_cached_copy_is_safe():
    grid = so3_grid(1, F64)
    trace = torch.einsum("aij,bij->ab", grid, grid)
    trace.fill_diagonal_(-1.0)
    assert trace.max() < 3.0 - 1e-3  # no two grid rotations coincide
    grid[0] = 0.0
    torch.testing.assert_close(so3_grid(1, F64)[0] @ so3_grid(1, F64)[0].T, torch.eye(3, dtype=F64))
    assert so3_grid(2).dtype == torch.float32


def _nearest(R, grid):
    scores = torch.cat([c.reshape(-1, 9) @ grid.reshape(-1, 9).T for c in R.split(10000)])
    best, idx = scores.max(dim=1)  # trace(G^T R) = 1 + 2 cos(angle)
    return torch.arccos(((best - 1) / 2).clamp(-1, 1)), idx


@pytest.mark.parametrize("level", [1, 2, 3])
def test_every_rotation_lies_within_covering_radius(level):
    R = random_rotation(2000, generator=torch.Generator().manual_seed(level), dtype=F64)
    dist, _ = _nearest(R, so3_grid(level, F64))
    assert dist.max() <= covering_radius(level)
    assert dist.max() > 0.4 * covering_radius(level)  # the bound is not vacuous (measured ~0.56)


@pytest.mark.parametrize("level", [1, 2])
def test_nearest_cell_counts_are_poisson_like(level):
    R = random_rotation(50000, generator=torch.Generator().manual_seed(10 + level))
    _, idx = _nearest(R, so3_grid(level))  # float32: ties at cell borders do not matter here
    counts = torch.bincount(idx, minlength=grid_size(level)).double()
    poisson_cv = 1 / math.sqrt(counts.mean())
    assert counts.std() / counts.mean() < 1.15 * poisson_cv  # equal volumes leave only sampling noise


def test_invalid_levels_raise():
    with pytest.raises(InvalidInputError, match="level"):
        so3_grid(-1)
    with pytest.raises(InvalidInputError, match="level"):
        covering_radius(9)
    with pytest.raises(InvalidInputError, match="power of 2"):
        healpix_pix2ang_nested(3, np.arange(3))

"""Convex parts for simulation: shipped, the mesh itself, or CoACD through the disk cache."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from equigrasp.errors import InvalidInputError
from equigrasp.objects import DecompositionParams, ObjectModel, cache_dir, load_object
from equigrasp.objects import decompose

# cheap CoACD settings: about 0.2 s on the coarse torus below
FAST = DecompositionParams(threshold=0.3, mcts_iterations=10, mcts_nodes=5, mcts_max_depth=2, resolution=500)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("EQUIGRASP_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture
def torus():
    mesh = trimesh.creation.torus(0.04, 0.012, major_sections=16, minor_sections=8)
    return ObjectModel.from_trimesh(mesh, "test/torus")


@pytest.fixture
def count_coacd(monkeypatch):
    calls = []
    real = decompose._run_coacd

    def counted(mesh, params):
        calls.append(params)
        return real(mesh, params)

    monkeypatch.setattr(decompose, "_run_coacd", counted)
    return calls


def test_cache_dir_follows_environment(cache):
    assert cache_dir() == cache


def test_coacd_result_is_cached_on_disk(cache, torus, count_coacd):
    first = torus.convex_parts(FAST)
    assert len(count_coacd) == 1 and len(first) >= 2
    assert all(part.is_convex for part in first)
    files = list((cache / "convex").iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz"  # no temporary file left behind
    second = torus.convex_parts(FAST)
    assert len(count_coacd) == 1  # cache hit
    assert len(second) == len(first)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
    # the parts cover the torus: their summed volume is at least the torus volume
    assert sum(p.volume for p in first) >= 0.99 * torus.volume


def test_cache_key_depends_on_mesh_and_parameters(torus):
    other = DecompositionParams(threshold=0.25)
    assert decompose.decomposition_key(torus.mesh, FAST) != decompose.decomposition_key(torus.mesh, other)
    moved = torus.mesh.copy().apply_translation([0.001, 0.0, 0.0])
    assert decompose.decomposition_key(torus.mesh, FAST) != decompose.decomposition_key(moved, FAST)


def test_cache_key_hashes_array_shapes_not_only_the_bytes(torus):
    """Moving the first face row's 24 bytes into a 'vertex' keeps the byte stream but not the mesh."""
    vertices, faces = np.asarray(torus.mesh.vertices, dtype=np.float64), np.asarray(torus.mesh.faces, dtype=np.int64)
    shifted = trimesh.Trimesh(vertices=np.vstack([vertices, faces[:1].view(np.float64)]), faces=faces[1:], process=False)
    assert vertices.tobytes() + faces.tobytes() == np.asarray(shifted.vertices).tobytes() + shifted.faces.tobytes()
    assert decompose.decomposition_key(torus.mesh, FAST) != decompose.decomposition_key(shifted, FAST)


def test_cache_file_is_written_atomically_with_normal_permissions(cache, torus, monkeypatch):
    torus.convex_parts(FAST)
    (entry,) = (cache / "convex").iterdir()
    umask = os.umask(0)
    os.umask(umask)
    assert entry.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0o600
    entry.unlink()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(decompose.np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        torus.convex_parts(FAST)
    assert list((cache / "convex").iterdir()) == []  # no entry and no temporary file


def test_corrupt_cache_entry_is_recomputed(cache, torus, count_coacd):
    torus.convex_parts(FAST)
    (entry,) = (cache / "convex").iterdir()
    entry.write_bytes(b"truncated")
    parts = torus.convex_parts(FAST)
    assert len(count_coacd) == 2 and len(parts) >= 2


def test_convex_primitive_is_its_own_part(cache, count_coacd):
    sphere = load_object("primitives/sphere_r030")
    (part,) = sphere.convex_parts()
    assert part.volume == pytest.approx(sphere.volume)
    assert not count_coacd and not cache.exists()


def test_invalid_parameters_are_rejected():
    with pytest.raises(InvalidInputError, match="threshold"):
        DecompositionParams(threshold=0.0)
    with pytest.raises(InvalidInputError, match="preprocess_mode"):
        DecompositionParams(preprocess_mode="fast")

"""Atomic writes: all or nothing, usual permissions, no temporary files left."""

from __future__ import annotations

import os
import stat

import pytest

from equigrasp._io import atomic_path, atomic_write


def test_atomic_write_replaces_whole_file_with_usual_permissions(tmp_path):
    target = tmp_path / "sub" / "out.txt"
    with atomic_write(target, "w") as f:
        f.write("hello")
        assert not target.exists(), "visible before it is complete"
    assert target.read_text() == "hello"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask
    assert [p.name for p in target.parent.iterdir()] == ["out.txt"]


def test_failed_write_keeps_the_old_file_and_cleans_up(tmp_path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_write(target) as f:
            f.write(b"new, half written")
            raise RuntimeError("boom")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


def test_atomic_path_for_writers_that_open_the_file_themselves(tmp_path):
    target = tmp_path / "x.dat"
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp != target
        tmp.write_bytes(b"data")
    assert target.read_bytes() == b"data"
    assert [p.name for p in tmp_path.iterdir()] == ["x.dat"]


def test_atomic_write_refuses_read_modes(tmp_path):
    with pytest.raises(ValueError, match="for writing"):
        with atomic_write(tmp_path / "x", "rb"):
            pass


def test_read_document_gives_clear_errors(tmp_path):
    from equigrasp._io import read_document
    from equigrasp.errors import InvalidInputError

    path = tmp_path / "doc.json"
    kwargs = dict(kind="test document", missing="make one first", fix="; rewrite it")
    with pytest.raises(InvalidInputError, match="not found: make one first"):
        read_document(path, "eg-test", 2, **kwargs)
    path.write_text("{not json")
    with pytest.raises(InvalidInputError, match=r"not valid JSON .*; rewrite it"):
        read_document(path, "eg-test", 2, **kwargs)
    path.write_text('{"format": "other", "version": 1}')
    with pytest.raises(InvalidInputError, match=r"not an equigrasp test document \(format 'eg-test'\); rewrite it"):
        read_document(path, "eg-test", 2, **kwargs)
    path.write_text('{"format": "eg-test", "version": 3}')
    with pytest.raises(InvalidInputError, match="test document version 3 is newer than this equigrasp reads"):
        read_document(path, "eg-test", 2, **kwargs)
    path.write_text('{"format": "eg-test", "version": 2, "x": [1]}')
    assert read_document(path, "eg-test", 2, **kwargs) == {"format": "eg-test", "version": 2, "x": [1]}

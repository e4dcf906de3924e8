"""Atomic writes: whole or nothing, normal permissions."""

import os
import stat

import pytest

from pgr2m.files import atomic_path, write_text_atomic


def test_atomic_write_and_permissions(tmp_path):
    p = write_text_atomic(tmp_path / "a" / "x.txt", "hello")
    assert p.read_text() == "hello"
    mode = stat.S_IMODE(os.stat(p).st_mode)
    assert mode == 0o666 & ~_umask()


def test_failure_leaves_nothing(tmp_path):
    target = tmp_path / "y.bin"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise RuntimeError("boom")
    assert not target.exists() and list(tmp_path.iterdir()) == []


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m

"""Shared file helpers: atomic writes, write-if-changed, sha256."""
import hashlib

import pytest

from avlib.files import atomic_write, file_sha256, write_if_changed


def test_atomic_write_replaces_whole_file_and_cleans_up_on_failure(tmp_path):
    p = tmp_path / "sub" / "a.bin"
    atomic_write(p, lambda fh: fh.write(b"old"))
    assert p.read_bytes() == b"old"

    def broken(fh):
        fh.write(b"partial")
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        atomic_write(p, broken, durable=True)
    assert p.read_bytes() == b"old"  # untouched
    assert sorted(x.name for x in p.parent.iterdir()) == ["a.bin"]  # no temp file left
    atomic_write(p, lambda fh: fh.write(b"new"), durable=True)
    assert p.read_bytes() == b"new"


def test_write_if_changed_and_sha256(tmp_path):
    p = tmp_path / "m.txt"
    assert write_if_changed(p, b"abc") is True
    mtime = p.stat().st_mtime_ns
    assert write_if_changed(p, b"abc") is False and p.stat().st_mtime_ns == mtime
    assert write_if_changed(p, b"abd") is True and p.read_bytes() == b"abd"
    assert file_sha256(p) == hashlib.sha256(b"abd").hexdigest()

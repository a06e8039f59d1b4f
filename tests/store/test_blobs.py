"""Content-addressed blob store."""
from __future__ import annotations

import hashlib
import io
from pathlib import Path

import pytest

from store.blobs import BlobStore


def test_put_is_content_addressed_and_idempotent(tmp_path: Path) -> None:
    bs = BlobStore(tmp_path / "blobs")
    data = b"x" * 3_000_001
    sha = bs.put_bytes(data)
    assert sha == hashlib.sha256(data).hexdigest()
    p = bs.path(sha)
    assert p == tmp_path / "blobs" / sha[:2] / sha[2:] and p.read_bytes() == data
    inode = p.stat().st_ino
    assert bs.put_bytes(data) == sha and p.stat().st_ino == inode  # not rewritten
    sha2, size = bs.put_stream(io.BytesIO(data))
    assert (sha2, size) == (sha, len(data))
    assert list((tmp_path / "blobs" / "tmp").iterdir()) == []  # no temp files left
    assert bs.all_digests() == {sha}


def test_rejects_non_digest(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        BlobStore(tmp_path).path("../../etc/passwd")


def test_adopt_many_renames_all_and_leaves_duplicates_when_asked(tmp_path: Path) -> None:
    bs = BlobStore(tmp_path / "blobs")
    old = bs.put_bytes(b"already stored")
    up = tmp_path / "upload"
    up.mkdir()
    items = []
    for i, data in enumerate([b"a" * 1000, b"b" * 2000, b"already stored", b"a" * 1000]):
        p = up / f"{i:05d}.part"
        p.write_bytes(data)
        items.append((p, hashlib.sha256(data).hexdigest()))
    bs.adopt_many(items, leave_duplicates=True)
    assert bs.all_digests() == {old} | {sha for _, sha in items}
    for _, sha in items:
        assert hashlib.sha256(bs.path(sha).read_bytes()).hexdigest() == sha
    assert sorted(p.name for p in up.iterdir()) == ["00002.part", "00003.part"]  # the duplicates, for the caller
    again = up / "again.part"
    again.write_bytes(b"b" * 2000)
    bs.adopt_many([(again, items[1][1])])
    assert not again.exists()  # by default a duplicate's temp file is removed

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

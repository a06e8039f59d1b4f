"""Content-addressed file store: ``DATA_DIR/blobs/ab/abcdef...`` keyed by
the sha256 of the content. Writes are atomic (temp file in the same
directory, fsync, rename), so a reader never sees a partial blob and a crash
leaves at most a stray ``*.tmp`` file."""
from __future__ import annotations

import hashlib
import os
import re
import uuid
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import BinaryIO

_HEX64 = re.compile(r"^[0-9a-f]{64}$")
CHUNK = 1 << 20


class BlobCorrupt(Exception):
    """A blob is missing, or its content no longer has its digest."""

    def __init__(self, sha256: str, reason: str) -> None:
        super().__init__(f"blob {sha256[:12]}...: {reason}")
        self.sha256, self.reason = sha256, reason


class BlobStore:
    """Blobs under ``root`` (usually DATA_DIR/blobs)."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        self.tmp_dir = self.root / "tmp"
        # read_verified(): digests verified at (size, mtime_ns), and the damaged ones seen
        self._verified: dict[str, tuple[int, int]] = {}
        self.damaged: dict[str, str] = {}

    def path(self, sha256: str) -> Path:
        """Where the blob with this hex digest lives (it may not exist)."""
        if not _HEX64.match(sha256):
            raise ValueError(f"not a sha256 hex digest: {sha256!r}")
        return self.root / sha256[:2] / sha256[2:]

    def exists(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    def put_bytes(self, data: bytes) -> str:
        """Store ``data``; return its sha256 hex digest. Idempotent."""
        sha = hashlib.sha256(data).hexdigest()
        if self.exists(sha):
            os.utime(self.path(sha))  # as in adopt(): spare it from garbage collection
            return sha
        tmp = self.new_tmp_path()
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        self.adopt(tmp, sha)
        return sha

    def put_stream(self, src: BinaryIO) -> tuple[str, int]:
        """Copy a file object in 1 MiB chunks; return (sha256, size)."""
        tmp = self.new_tmp_path()
        h = hashlib.sha256()
        size = 0
        with open(tmp, "wb") as f:
            while chunk := src.read(CHUNK):
                h.update(chunk)
                f.write(chunk)
                size += len(chunk)
            f.flush()
            os.fsync(f.fileno())
        sha = h.hexdigest()
        self.adopt(tmp, sha)
        return sha, size

    def new_tmp_path(self) -> Path:
        """A fresh temp file path on the blob filesystem (for streamed writes
        that compute the digest as they go; finish with :meth:`adopt`)."""
        self.tmp_dir.mkdir(parents=True, exist_ok=True)
        return self.tmp_dir / f"{uuid.uuid4().hex}.tmp"

    def adopt(self, tmp: Path, sha256: str) -> Path:
        """Move an fsynced temp file into place as blob ``sha256`` (or drop it
        when the blob already exists). The caller guarantees the digest."""
        dest = self.path(sha256)
        if dest.is_file():
            tmp.unlink(missing_ok=True)
            os.utime(dest)  # fresh mtime: garbage collection spares blobs about to be referenced
            return dest
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp, dest)
        _fsync_dir(dest.parent)
        return dest

    def adopt_many(self, items: Iterable[tuple[Path, str]], *, leave_duplicates: bool = False) -> None:
        """:meth:`adopt` for many fsynced temp files ``(tmp, sha256)``: all
        are renamed, then their directories are fsynced at once, in parallel
        (the journal commits them together: ~5 ms for 20 files here, ~70 ms
        one after the other). ``leave_duplicates``: a temp file whose blob
        exists already is left in place for the caller to remove (an upload
        removes its temp directory after answering)."""
        dirs: set[Path] = set()
        for tmp, sha in items:
            dest = self.path(sha)
            if dest.is_file():
                if not leave_duplicates:
                    tmp.unlink(missing_ok=True)
                os.utime(dest)
                continue
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp, dest)
            dirs.add(dest.parent)
        _fsync_dirs(dirs)

    def read_bytes(self, sha256: str) -> bytes:
        return self.path(sha256).read_bytes()

    def read_verified(self, sha256: str) -> bytes:
        """The blob's bytes, checked against its digest (skipped while its
        size and mtime are those of the last good check). Raises BlobCorrupt
        (missing, unreadable, or another digest) and remembers it in
        ``damaged``."""
        p = self.path(sha256)
        try:
            st = p.stat()
            data = p.read_bytes()
        except OSError as e:
            self.damaged[sha256] = f"missing or unreadable ({e.strerror or type(e).__name__})"
            raise BlobCorrupt(sha256, self.damaged[sha256]) from None
        stamp = (st.st_size, st.st_mtime_ns)
        if self._verified.get(sha256) != stamp:
            if hashlib.sha256(data).hexdigest() != sha256:
                self._verified.pop(sha256, None)
                self.damaged[sha256] = "content does not match its sha256"
                raise BlobCorrupt(sha256, self.damaged[sha256])
            self._verified[sha256] = stamp
        self.damaged.pop(sha256, None)
        return data

    def size_verified(self, sha256: str) -> int:
        """The size of a blob whose content checks (see read_verified)."""
        return len(self.read_verified(sha256))

    def open(self, sha256: str) -> BinaryIO:
        return open(self.path(sha256), "rb")

    def all_digests(self) -> set[str]:
        """Digests of every blob file on disk (for garbage collection)."""
        out: set[str] = set()
        if not self.root.is_dir():
            return out
        for d in self.root.iterdir():
            if d.is_dir() and len(d.name) == 2:
                out.update(d.name + p.name for p in d.iterdir() if len(p.name) == 62)
        return out


def _fsync_dir(d: Path) -> None:
    fd = os.open(d, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dirs(dirs: set[Path]) -> None:
    if len(dirs) <= 1:
        for d in dirs:
            _fsync_dir(d)
        return
    with ThreadPoolExecutor(max_workers=min(16, len(dirs)), thread_name_prefix="blob-dir-fsync") as pool:
        for fut in [pool.submit(_fsync_dir, d) for d in dirs]:
            fut.result()

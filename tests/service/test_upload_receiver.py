"""service.upload.receive_multipart driven directly: file digests computed
by the hash threads match the content whatever the chunking, and a rejected
upload stops them and leaves nothing behind."""
from __future__ import annotations

import asyncio
import hashlib
import os
from pathlib import Path
from types import SimpleNamespace

import pytest
from starlette.requests import Request

from service.errors import ApiError
from service.upload import Upload, receive_multipart

BOUNDARY = "test-boundary-1234"


def _body(files: list[tuple[str, bytes]], config: str = "{}") -> bytes:
    parts = [f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="config"\r\n\r\n{config}\r\n'.encode()]
    for name, data in files:
        parts.append(f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="images"; filename="{name}"\r\n'
                     f"Content-Type: image/jpeg\r\n\r\n".encode() + data + b"\r\n")
    return b"".join(parts) + f"--{BOUNDARY}--\r\n".encode()


def _request(body: bytes, chunk_sizes: list[int]) -> Request:
    chunks, pos, i = [], 0, 0
    while pos < len(body):
        n = chunk_sizes[i % len(chunk_sizes)]
        chunks.append(body[pos:pos + n])
        pos, i = pos + n, i + 1

    async def receive() -> dict:
        if chunks:
            c = chunks.pop(0)
            return {"type": "http.request", "body": c, "more_body": bool(chunks)}
        return {"type": "http.disconnect"}

    scope = {"type": "http", "method": "POST", "path": "/", "query_string": b"",
             "headers": [(b"content-type", f"multipart/form-data; boundary={BOUNDARY}".encode()),
                         (b"content-length", str(len(body)).encode())],
             "app": SimpleNamespace(state=SimpleNamespace(draining=None))}
    return Request(scope, receive)


def _receive(tmp_path: Path, body: bytes, chunk_sizes: list[int], **limits: int) -> Upload:
    opts = {"max_bytes": 1 << 30, "max_files": 100, "max_field_bytes": 10_000, **limits}
    return asyncio.run(receive_multipart(_request(body, chunk_sizes), tmp_path / "uploads",
                                         file_fields={"images"}, text_fields={"config"}, **opts))


@pytest.mark.parametrize("chunk_sizes", [[262144], [1, 7, 4093, 65536, 3], [1 << 20, 100]])
def test_digests_match_whatever_the_chunking(tmp_path: Path, chunk_sizes: list[int]) -> None:
    files = [(f"img{i}.jpg", os.urandom(n)) for i, n in enumerate([0, 1, 5000, 3 * 1024 * 1024 + 17, 700_001])]
    files.append(("same.jpg", files[3][1]))
    up = _receive(tmp_path, _body(files), chunk_sizes)
    try:
        assert up.fields == {"config": "{}"}
        assert [(f.name, f.size, f.sha256) for f in up.files] == [
            (name, len(data), hashlib.sha256(data).hexdigest()) for name, data in files]
        assert all(f.synced and f.tmp_path.read_bytes() == data for f, (_, data) in zip(up.files, files, strict=True))
    finally:
        up.cleanup()
    assert list((tmp_path / "uploads").iterdir()) == []


def test_rejected_mid_file_stops_hashing_and_cleans_up(tmp_path: Path) -> None:
    files = [("a.jpg", os.urandom(2_000_000)), ("b.jpg", os.urandom(3_000_000))]
    with pytest.raises(ApiError) as e:
        _receive(tmp_path, _body(files), [65536], max_file_bytes=2_500_000)
    assert e.value.status == 413 and e.value.code == "file_too_large"
    assert list((tmp_path / "uploads").iterdir()) == []


def test_body_ending_inside_a_file_is_422_and_cleans_up(tmp_path: Path) -> None:
    body = _body([("a.jpg", os.urandom(1_000_000))])
    with pytest.raises(ApiError) as e:
        _receive(tmp_path, body[:600_000], [65536])
    assert e.value.status == 422
    assert list((tmp_path / "uploads").iterdir()) == []

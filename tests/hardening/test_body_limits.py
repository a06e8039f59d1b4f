"""Request bodies are guarded before they are read (docs/hardening.md):
every JSON POST answers 401 without a key and 413 over CALSVC_MAX_JSON_BYTES
without reading the body, and the server's memory stays flat while a large
body is refused. Raw sockets, so that "without reading" is observable: the
answer arrives while the declared body has not been sent at all."""
from __future__ import annotations

import json
import socket
import time

import pytest

from tests.hardening.conftest import Server, image_files, left_images, submit, wait_done

JSON_POSTS = ["/api/v1/calibrations/{id}/rerun", "/api/v1/calibrations/{id}/stereo-error-model",
              "/api/v1/calibrations/{id}/selfcal", "/api/v1/calibrations/{id}/cancel"]


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def _raw(server: Server, head: str, body_chunks=(), timeout: float = 20) -> tuple[int, dict]:
    """Send ``head`` (request line + headers), then ``body_chunks`` while the
    server lets us; return (status, JSON body) of the answer."""
    host, port = server.url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=timeout) as s:
        s.sendall(head.encode())
        for chunk in body_chunks:
            try:
                s.sendall(chunk)
            except (BrokenPipeError, ConnectionResetError):
                break
        data = b""
        try:
            while b"\r\n\r\n" not in data or len(data.split(b"\r\n\r\n", 1)[1]) < _length(data):
                got = s.recv(65536)
                if not got:
                    break
                data += got
        except ConnectionResetError:
            pass
    status = int(data.split(b" ", 2)[1])
    return status, json.loads(data.split(b"\r\n\r\n", 1)[1] or b"{}")


def _length(data: bytes) -> int:
    for line in data.split(b"\r\n\r\n", 1)[0].split(b"\r\n")[1:]:
        k, _, v = line.partition(b":")
        if k.strip().lower() == b"content-length":
            return int(v)
    return 1 << 30


@pytest.fixture(scope="module")
def job_id(keyed_server: Server, datasets) -> str:
    with keyed_server.client("a") as c:
        r = submit(c, image_files(left_images(datasets, 4)))
        assert r.status_code == 202, r.text
        return wait_done(c, r.json()["id"])["id"]


@pytest.mark.parametrize("path", JSON_POSTS)
def test_no_key_is_401_before_the_body(keyed_server: Server, job_id: str, path: str) -> None:
    head = (f"POST {path.format(id=job_id)} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            f"Content-Length: {300 * 1024**2}\r\n\r\n")
    t0 = time.monotonic()
    status, body = _raw(keyed_server, head)  # no body byte sent: the answer cannot depend on reading it
    assert status == 401 and body["error"]["code"] == "unauthorized", body
    assert time.monotonic() - t0 < 10


@pytest.mark.parametrize("path", JSON_POSTS[:3])
def test_declared_large_body_is_413_before_the_body(keyed_server: Server, job_id: str, path: str) -> None:
    head = (f"POST {path.format(id=job_id)} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            f"Authorization: Bearer {keyed_server.keys['a']}\r\nContent-Length: {300 * 1024**2}\r\n\r\n")
    status, body = _raw(keyed_server, head)
    assert status == 413 and body["error"]["code"] == "payload_too_large", body
    assert body["error"]["detail"]["max_json_bytes"] == 1024**2


def test_chunked_body_is_cut_at_the_limit_and_memory_stays_flat(keyed_server: Server, job_id: str) -> None:
    """A chunked body (no Content-Length) of up to 64 MiB, with a key: 413 at
    the limit, the server's RSS grows by far less than the body."""
    before = _rss_mib(keyed_server.proc.pid)
    chunk = b"[" + b"1," * (512 * 1024) + b"1]"
    frame = f"{len(chunk):x}\r\n".encode() + chunk + b"\r\n"
    head = (f"POST /api/v1/calibrations/{job_id}/rerun HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            f"Authorization: Bearer {keyed_server.keys['a']}\r\nTransfer-Encoding: chunked\r\n\r\n")
    status, body = _raw(keyed_server, head, [frame] * 64)
    assert status == 413, body
    assert _rss_mib(keyed_server.proc.pid) - before < 32


def test_small_json_rerun_still_works(keyed_server: Server, job_id: str) -> None:
    with keyed_server.client("a") as c:
        r = c.post(f"/api/v1/calibrations/{job_id}/rerun", json={"config": {"lensmodel": "LENSMODEL_OPENCV4"}})
        assert r.status_code == 202, r.text
        bad = c.post(f"/api/v1/calibrations/{job_id}/rerun", json={"config": 3})
        assert bad.status_code == 422 and bad.json()["error"]["code"] == "invalid_request", bad.text
        multipart = c.post(f"/api/v1/calibrations/{job_id}/rerun", files={"x": ("a", b"1")})
        assert multipart.status_code == 415, multipart.text

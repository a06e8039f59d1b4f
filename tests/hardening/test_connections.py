"""Connections and shutdown (docs/hardening.md): a slow-header client is
answered 408 and disconnected after CALSVC_HEADER_TIMEOUT_SECONDS, an idle
keep-alive connection is closed after CALSVC_KEEP_ALIVE_SECONDS, a file part
with an empty file name is a clear 422, and an upload in flight when the
server gets SIGTERM answers 503 `shutting_down` (Retry-After) with nothing
stored. Raw sockets against a real `calsvc serve`."""
from __future__ import annotations

import json
import select
import signal
import socket
import time
from pathlib import Path

import httpx
import pytest

from store.db import connect_data_dir
from tests.hardening.conftest import (
    BOARD,
    Server,
    assert_error_shape,
    create_key,
    image_files,
    left_images,
    start_server,
    stop_server,
    submit,
)

HEADER_TIMEOUT = 2.0
KEEP_ALIVE = 1


@pytest.fixture(scope="module")
def timed_server(tmp_path_factory: pytest.TempPathFactory) -> Server:
    data = tmp_path_factory.mktemp("connections") / "data"
    srv = start_server(data, workers=0, keys={"admin": create_key(data)},
                       env_extra={"CALSVC_HEADER_TIMEOUT_SECONDS": str(HEADER_TIMEOUT),
                                  "CALSVC_KEEP_ALIVE_SECONDS": str(KEEP_ALIVE)})
    yield srv
    assert stop_server(srv) == 0, srv.log.read_text()[-3000:]


def _connect(server: Server) -> socket.socket:
    host, port = server.url.removeprefix("http://").split(":")
    return socket.create_connection((host, int(port)), timeout=15)


def _closed_after(s: socket.socket, t0: float, limit: float) -> tuple[float | None, bytes]:
    """Read until the server closes (or ``limit`` s after t0): (seconds to
    the close or None, bytes received)."""
    got = b""
    while time.monotonic() - t0 < limit:
        r, _, _ = select.select([s], [], [], 0.05)
        if r:
            try:
                chunk = s.recv(65536)
            except ConnectionResetError:
                return time.monotonic() - t0, got
            if not chunk:
                return time.monotonic() - t0, got
            got += chunk
    return None, got


def _length(data: bytes) -> int:
    for line in data.split(b"\r\n\r\n", 1)[0].split(b"\r\n")[1:]:
        k, _, v = line.partition(b":")
        if k.strip().lower() == b"content-length":
            return int(v)
    raise AssertionError(f"no content-length in {data[:300]!r}")


def test_slow_headers_are_cut(timed_server: Server) -> None:
    """Slowloris: the request line and headers one byte every 0.2 s (a 2 s
    header budget lasts 10 bytes): 408 in the one shape, then closed."""
    head = f"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Pad: {'a' * 200}\r\n\r\n".encode()
    s = _connect(timed_server)
    t0 = time.monotonic()
    closed, got = None, b""
    with s:
        for b in head:
            try:
                s.sendall(bytes([b]))
            except (BrokenPipeError, ConnectionResetError):
                break
            closed, got = _closed_after(s, time.monotonic(), 0.2)
            if closed is not None:
                break
        elapsed = time.monotonic() - t0
    assert closed is not None, "the server kept the slow-header connection open"
    assert HEADER_TIMEOUT - 0.3 < elapsed < HEADER_TIMEOUT + 1.5, elapsed
    status_line, _, rest = got.partition(b"\r\n")
    assert status_line == b"HTTP/1.1 408 Request Timeout", got
    assert json.loads(rest.split(b"\r\n\r\n", 1)[1])["error"]["code"] == "request_timeout"


def test_silent_connection_is_cut(timed_server: Server) -> None:
    s = _connect(timed_server)
    with s:
        closed, _ = _closed_after(s, time.monotonic(), HEADER_TIMEOUT + 3)
    assert closed is not None and HEADER_TIMEOUT - 0.3 < closed < HEADER_TIMEOUT + 1.5, closed


def test_idle_keep_alive_is_closed(timed_server: Server) -> None:
    """Two requests on one connection work; idle after the second, the
    connection is closed after the keep-alive time (not the header budget)."""
    s = _connect(timed_server)
    with s:
        for _ in range(2):
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            data = b""
            while b"\r\n\r\n" not in data or len(data.split(b"\r\n\r\n", 1)[1]) < _length(data):
                data += s.recv(65536)
            assert data.startswith(b"HTTP/1.1 200"), data
            time.sleep(KEEP_ALIVE / 2)  # idle for less than the keep-alive: kept
        t0 = time.monotonic() - KEEP_ALIVE / 2
        closed, _ = _closed_after(s, t0, KEEP_ALIVE + 3)
    assert closed is not None and KEEP_ALIVE - 0.2 < closed < KEEP_ALIVE + 1.0, closed


def test_empty_file_name_is_a_clear_422(timed_server: Server, datasets) -> None:
    jpg = left_images(datasets, 1)[0].read_bytes()
    with timed_server.client() as c:
        # httpx (like curl) leaves filename="" out of the part
        err = assert_error_shape(submit(c, image_files(left_images(datasets, 3)) + [("images", ("", jpg, "image/jpeg"))]),
                                 422, "invalid_request")
        assert "empty file name" in err["message"] and "part 4" in err["message"], err
        assert err["detail"] == {"field": "images", "part": 4, "reason": "empty_filename"}
        body = (b'--b\r\nContent-Disposition: form-data; name="config"\r\n\r\n{"board": "' + BOARD.encode()
                + b'"}\r\n--b\r\nContent-Disposition: form-data; name="images"; filename=""\r\n'
                b"Content-Type: image/jpeg\r\n\r\n" + jpg + b"\r\n--b--\r\n")
        err = assert_error_shape(c.post("/api/v1/calibrations", content=body,
                                        headers={"content-type": "multipart/form-data; boundary=b"}),
                                 422, "invalid_request")
        assert err["detail"]["reason"] == "empty_filename", err
        assert c.get("/api/v1/calibrations").json()["items"] == []  # neither became a job


def test_upload_in_flight_at_sigterm_is_503(tmp_path: Path, datasets) -> None:
    """A slow upload (4 KiB every 0.1 s of a declared 2 MiB body) when the
    server gets SIGTERM: 503 `shutting_down` with Retry-After, the server
    exits cleanly, no job and no temp file is left."""
    data = tmp_path / "data"
    token = create_key(data)
    srv = start_server(data, workers=0, keys={"admin": token})
    try:
        cfg = json.dumps({"board": BOARD}).encode()
        req = httpx.Request("POST", "http://x/api/v1/calibrations", data={"config": cfg.decode()},
                            files=image_files(left_images(datasets, 3)) + [("images", ("big.jpg", b"\xff" * (2 << 20),
                                                                                     "image/jpeg"))])
        body = req.read()
        head = (f"POST /api/v1/calibrations HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\n"
                f"Content-Type: {req.headers['content-type']}\r\nContent-Length: {len(body)}\r\n\r\n").encode()
        s = _connect(srv)
        with s:
            s.sendall(head)
            t0, sent, signalled = time.monotonic(), 0, None
            got = b""
            while sent < len(body) and time.monotonic() - t0 < 30:
                s.sendall(body[sent:sent + 4096])
                sent += 4096
                if signalled is None and time.monotonic() - t0 > 1.0:
                    srv.proc.send_signal(signal.SIGTERM)
                    signalled = time.monotonic()
                r, _, _ = select.select([s], [], [], 0.1)
                if r:
                    break
            assert signalled is not None and sent < len(body)
            _, got = _closed_after(s, time.monotonic(), 15)
            answered = time.monotonic() - signalled
        head_b, _, payload = got.partition(b"\r\n\r\n")
        lines = head_b.split(b"\r\n")
        assert lines[0] == b"HTTP/1.1 503 Service Unavailable", got[:500]
        headers = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(b":") for ln in lines[1:])}
        assert headers[b"retry-after"] == b"5" and headers[b"content-type"].startswith(b"application/json")
        err = json.loads(payload)["error"]
        assert err["code"] == "shutting_down" and err["detail"] == {"retryable": True}, err
        assert answered < 2.0, answered  # at once, not after the graceful-shutdown wait
        assert srv.proc.wait(timeout=30) == 0
    finally:
        if srv.proc.poll() is None:
            stop_server(srv)
    conn = connect_data_dir(data)
    try:
        assert conn.execute("SELECT COUNT(*) FROM jobs").fetchone()[0] == 0
        assert conn.execute("SELECT COUNT(*) FROM job_inputs").fetchone()[0] == 0
    finally:
        conn.close()
    assert list((data / "tmp" / "uploads").glob("*")) == []
    assert [p for p in (data / "blobs").rglob("*") if p.is_file()] == []  # nothing stored

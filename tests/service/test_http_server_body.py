"""service.http_server's protocol hands request bodies to the app without
uvicorn's copies (one chunk as it came, several joined): the app gets
every byte in order, whether the body comes in one write, in many small
ones that pile up while the app is busy, or over several keep-alive
requests on one connection. A real uvicorn server in a thread, raw sockets."""
from __future__ import annotations

import asyncio
import hashlib
import os
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import uvicorn

from service.http_server import READ_BYTES, _BodyChunks, header_timeout_protocol


def test_body_chunks_hand_on_one_chunk_without_a_copy() -> None:
    b = _BodyChunks()
    assert len(b) == 0 and bytes(b) == b""
    one = os.urandom(100_000)
    b += one
    assert bytes(b) is one and len(b) == 100_000
    b += b"xy"
    assert bytes(b) == one + b"xy" and len(b) == 100_002


async def _app(scope: dict, receive: Any, send: Any) -> None:
    if scope["type"] != "http":
        return
    h, n, messages, largest = hashlib.sha256(), 0, 0, 0
    while True:
        m = await receive()
        assert m["type"] == "http.request"
        assert type(m["body"]) is bytes
        h.update(m["body"])
        n += len(m["body"])
        messages += 1
        largest = max(largest, len(m["body"]))
        if scope["path"] == "/slow":
            await asyncio.sleep(0.03)  # chunks pile up meanwhile: several are joined
        if not m.get("more_body", False):
            break
    body = f"{n} {h.hexdigest()} {messages} {largest}".encode()
    await send({"type": "http.response.start", "status": 200,
                "headers": [(b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


@pytest.fixture(scope="module")
def server() -> Iterator[int]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = uvicorn.Config(_app, host="127.0.0.1", port=port, http=header_timeout_protocol(10.0), loop="asyncio",
                         lifespan="off", log_level="warning")
    srv = uvicorn.Server(cfg)
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    for _ in range(200):
        if srv.started:
            break
        time.sleep(0.02)
    assert srv.started
    yield port
    srv.should_exit = True
    th.join(10)


def _post(s: socket.socket, path: str, body: bytes, piece: int, gap_s: float = 0.0) -> bytes:
    s.sendall(f"POST {path} HTTP/1.1\r\nHost: x\r\nContent-Length: {len(body)}\r\n\r\n".encode())
    for i in range(0, len(body), piece):
        s.sendall(body[i:i + piece])
        if gap_s:
            time.sleep(gap_s)
    got = b""
    while b"\r\n\r\n" not in got:
        got += s.recv(65536)
    head, rest = got.split(b"\r\n\r\n", 1)
    length = int(next(line.split(b":")[1] for line in head.split(b"\r\n") if line.lower().startswith(b"content-length")))
    while len(rest) < length:
        rest += s.recv(65536)
    return rest


@pytest.mark.parametrize(("path", "piece"), [("/fast", 1 << 20), ("/fast", 1000), ("/slow", 70_001)])
def test_every_body_byte_reaches_the_app_in_order(server: int, path: str, piece: int) -> None:
    with socket.create_connection(("127.0.0.1", server), timeout=30) as s:
        for size in (0, 1, 3_000_001, 65_537):  # keep-alive: one request after the other
            body = os.urandom(size)
            n, digest, _, _ = _post(s, path, body, piece).decode().split()
            assert (int(n), digest) == (size, hashlib.sha256(body).hexdigest())


def test_pieces_that_pile_up_are_joined_in_order(server: int) -> None:
    with socket.create_connection(("127.0.0.1", server), timeout=30) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        body = os.urandom(40 * 100)
        # 100-byte pieces 2 ms apart while the app sleeps 30 ms per message: each message joins several
        n, digest, messages, _ = _post(s, "/slow", body, 100, gap_s=0.002).decode().split()
        assert (int(n), digest) == (len(body), hashlib.sha256(body).hexdigest())
        assert int(messages) < 40


def test_reads_are_larger_than_asyncio_s_256_kib(server: int) -> None:
    # 1 MiB reads (READ_BYTES): a large body arrives in fewer, larger chunks
    largest = []
    with socket.create_connection(("127.0.0.1", server), timeout=30) as s:
        for _ in range(3):
            body = os.urandom(16 << 20)
            n, digest, _, big = _post(s, "/fast", body, 1 << 20).decode().split()
            assert (int(n), digest) == (len(body), hashlib.sha256(body).hexdigest())
            largest.append(int(big))
    assert max(largest) > 256 * 1024 and max(largest) <= READ_BYTES

"""The uvicorn server `calsvc serve` runs (docs/hardening.md, "Connections
and shutdown"): uvicorn's httptools protocol with a header-read timeout
(reading 1 MiB at a time and handing body chunks to the app without
uvicorn's two copies of them), and
a server that tells in-flight uploads it is shutting down before its
graceful-shutdown wait (so they answer 503 instead of being cancelled into a
500)."""
from __future__ import annotations

import asyncio
import json
import logging
from typing import Any

import uvicorn
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

log = logging.getLogger("calsvc.http")

# Bytes asked of the socket per read: asyncio's selector transport asks 256
# KiB; an upload's body then reaches the app in a quarter of the chunks (each
# costs Python work: the event loop, the protocol, the multipart parser, the
# file write). bench_upload, interleaved A/B at load 4-6: server CPU 0.21-0.23
# vs 0.25-0.26 s per 99 MB upload (512 KiB and 2-4 MiB did no better). The
# buffer only exists while a read is answered: idle connections cost nothing.
READ_BYTES = 1 << 20


class Draining:
    """Set once when the server starts shutting down (app.state.draining)."""

    def __init__(self) -> None:
        self.is_set = False

    def set(self) -> None:
        self.is_set = True


def _timeout_answer() -> bytes:
    body = json.dumps({"error": {"code": "request_timeout", "message": "the request headers did not arrive in "
                                 "time; the connection is closed", "detail": None}}).encode()
    return (b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\nconnection: close\r\n"
            b"content-length: " + str(len(body)).encode() + b"\r\n\r\n" + body)


class _BodyChunks:
    """Stands in for uvicorn's per-request body buffer (a bytearray it
    extends with every chunk httptools hands over, then copies into bytes
    for each ``http.request`` message: two copies of every body byte). It
    keeps the chunks as they are and joins them only when more than one
    arrived before the app asked: usually one, handed on without a copy."""

    __slots__ = ("n", "parts")

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.n = 0

    def __iadd__(self, chunk: bytes) -> _BodyChunks:
        self.parts.append(chunk)
        self.n += len(chunk)
        return self

    def __len__(self) -> int:
        return self.n

    def __bytes__(self) -> bytes:
        return self.parts[0] if len(self.parts) == 1 else b"".join(self.parts)


def header_timeout_protocol(seconds: float) -> type[HttpToolsProtocol]:
    """uvicorn's httptools protocol, closing a connection whose request
    headers are not complete ``seconds`` after it opened or after the
    request's first byte (a slow-header client: uvicorn has no such limit;
    the idle time between requests is uvicorn's keep-alive timeout)."""

    class HeaderTimeoutProtocol(HttpToolsProtocol):
        _header_timer: asyncio.TimerHandle | None = None

        def _arm(self) -> None:
            if self._header_timer is None:
                self._header_timer = self.loop.call_later(seconds, self._headers_too_slow)

        def _disarm(self) -> None:
            if self._header_timer is not None:
                self._header_timer.cancel()
                self._header_timer = None

        def _headers_too_slow(self) -> None:
            self._header_timer = None
            if not self.transport.is_closing():
                log.warning("closing a connection from %s: headers not complete after %.1f s", self.client, seconds)
                self.transport.write(_timeout_answer())
                self.transport.close()

        def connection_made(self, transport: Any) -> None:  # type: ignore[override]
            super().connection_made(transport)
            if isinstance(getattr(transport, "max_size", None), int):  # asyncio's selector transport
                transport.max_size = READ_BYTES
            self._arm()

        def on_message_begin(self) -> None:
            super().on_message_begin()
            self._arm()

        def on_headers_complete(self) -> None:
            self._disarm()
            super().on_headers_complete()

        def on_body(self, body: bytes) -> None:
            cycle = self.cycle
            # uvicorn's own buffer (a fresh empty bytearray after every message) is swapped for one that
            # does not copy; another uvicorn's (bytes in older versions) is left as it is
            if cycle is not None and type(cycle.body) is bytearray and not cycle.body:
                cycle.body = _BodyChunks()  # type: ignore[assignment]
            super().on_body(body)

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

    return HeaderTimeoutProtocol


class DrainingServer(uvicorn.Server):
    """uvicorn.Server that sets ``draining`` and wakes every request waiting
    for body bytes before the graceful-shutdown wait begins."""

    def __init__(self, config: uvicorn.Config, draining: Draining) -> None:
        super().__init__(config)
        self.draining = draining

    async def shutdown(self, sockets: Any = None) -> None:
        self.draining.set()
        for connection in list(self.server_state.connections):
            cycle = getattr(connection, "cycle", None)
            if cycle is not None and not cycle.response_complete:
                cycle.message_event.set()  # its receive() returns; service.upload sees draining
        await super().shutdown(sockets)

"""ASGI middleware that guards every request body before a route reads it
(docs/hardening.md, "Unauthenticated memory"):

- with auth on, a request to ``/api/`` that carries a body but no
  well-formed ``Authorization: Bearer`` header answers 401 at once, without
  reading the body (FastAPI reads a JSON body before it runs the route's
  dependencies, so the key check in the route would come too late);
- a body that is not ``multipart/form-data`` (JSON, url-encoded, anything
  else) is limited to ``max_json_bytes``: a larger ``Content-Length``
  answers 413 at once, and a body without one is cut off at the first byte
  over the limit (413). Multipart uploads have their own streaming limits
  (service.upload).

The key itself (unknown, revoked, scope) is still checked by the route.
"""
from __future__ import annotations

import json
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

_BODY_METHODS = {"POST", "PUT", "PATCH", "DELETE"}


def _error(status: int, code: str, message: str, detail: Any = None) -> tuple[dict, bytes]:
    body = json.dumps({"error": {"code": code, "message": message, "detail": detail}}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
               (b"connection", b"close")]
    if status == 401:
        headers.append((b"www-authenticate", b'Bearer realm="calsvc"'))
    return {"type": "http.response.start", "status": status, "headers": headers}, body


def too_large_json(limit: int) -> tuple[dict, bytes]:
    return _error(413, "payload_too_large", f"request body exceeds the limit of {limit} bytes for a "
                  "non-multipart body", {"max_json_bytes": limit})


def _well_formed_bearer(value: bytes | None) -> bool:
    if value is None:
        return False
    scheme, _, token = value.strip().partition(b" ")
    token = token.strip()
    return scheme.lower() == b"bearer" and 0 < len(token) <= 200


class BodyLimits:
    """See the module docstring. ``auth_on``: whether keys are required."""

    def __init__(self, app: ASGIApp, *, max_json_bytes: int, auth_on: bool) -> None:
        self.app, self.limit, self.auth_on = app, max_json_bytes, auth_on

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in _BODY_METHODS:
            await self.app(scope, receive, send)
            return
        headers = dict(scope["headers"])
        length_raw = headers.get(b"content-length")
        length = int(length_raw) if length_raw is not None and length_raw.isdigit() else None
        has_body = length != 0 or b"transfer-encoding" in headers
        if not has_body:
            await self.app(scope, receive, send)
            return
        if self.auth_on and scope["path"].startswith("/api/") and not _well_formed_bearer(
                headers.get(b"authorization")):
            await _answer(send, *_error(401, "unauthorized", "an API key is required: send 'Authorization: "
                                        "Bearer TOKEN' (create one with `calsvc keys create`)"))
            return
        ctype = headers.get(b"content-type", b"").split(b";")[0].strip().lower()
        if ctype == b"multipart/form-data":
            await self.app(scope, receive, send)
            return
        if length is not None and length > self.limit:
            await _answer(send, *too_large_json(self.limit))
            return
        await self._limited(scope, receive, send)

    async def _limited(self, scope: Scope, receive: Receive, send: Send) -> None:
        state = {"seen": 0, "over": False, "started": False}

        async def limited_receive() -> Message:
            if state["over"]:
                return {"type": "http.disconnect"}
            msg = await receive()
            if msg["type"] == "http.request":
                state["seen"] += len(msg.get("body", b""))
                if state["seen"] > self.limit:
                    state["over"] = True
                    if not state["started"]:
                        state["started"] = True
                        await _answer(send, *too_large_json(self.limit))
                    return {"type": "http.disconnect"}
            return msg

        async def guarded_send(msg: Message) -> None:
            if state["over"]:
                return  # our 413 went out instead
            if msg["type"] == "http.response.start":
                state["started"] = True
            await send(msg)

        await self.app(scope, limited_receive, guarded_send)


async def _answer(send: Send, start: dict, body: bytes) -> None:
    await send(start)
    await send({"type": "http.response.body", "body": body})

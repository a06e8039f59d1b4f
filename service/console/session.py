"""Console sign-in: the cookie ``calsvc_session`` holds ``SID.SIG``, SIG the
base64url HMAC-SHA256 of ``console:SID`` under the data dir's link secret
(service.report_links). SID names a server-side session row
(store.console_sessions) with its own expiry, acting for one API key; the
key is looked up on every request, so a revoked key signs its sessions out."""
from __future__ import annotations

import base64
import hashlib
import hmac

from fastapi import Request
from fastapi.responses import Response

from service.auth import ANONYMOUS_ADMIN, Principal
from service.report_links import report_secret
from store.console_sessions import session_key
from store.db import Conn
from store.keys import get_key

COOKIE = "calsvc_session"


def _sig(secret: bytes, sid: str) -> str:
    mac = hmac.new(secret, f"console:{sid}".encode(), hashlib.sha256).digest()
    return base64.urlsafe_b64encode(mac).decode().rstrip("=")


def cookie_value(request: Request, sid: str) -> str:
    return f"{sid}.{_sig(report_secret(request), sid)}"


def session_id(request: Request) -> str | None:
    """The session id of a well-signed cookie, else None."""
    raw = request.cookies.get(COOKIE)
    if not raw or len(raw) > 200:
        return None
    sid, _, sig = raw.partition(".")
    if not sid or not sig or not hmac.compare_digest(sig.encode(), _sig(report_secret(request), sid).encode()):
        return None
    return sid


def console_principal(request: Request, conn: Conn) -> Principal | None:
    """Who is signed in (None: nobody, an ended / expired session, a revoked key)."""
    if request.app.state.settings.auth == "off":
        return ANONYMOUS_ADMIN
    sid = session_id(request)
    if sid is None:
        return None
    key_id = session_key(conn, sid)
    key = get_key(conn, key_id) if key_id is not None else None
    return None if key is None else Principal.of_key(key)


def set_cookie(response: Response, request: Request, sid: str, max_age: float) -> None:
    response.set_cookie(COOKIE, cookie_value(request, sid), max_age=int(max_age), httponly=True, samesite="strict",
                        secure=request.url.scheme == "https", path="/")


def clear_cookie(response: Response, request: Request) -> None:
    response.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict", secure=request.url.scheme == "https")

"""Response headers every answer carries (docs/hardening.md):
``X-Content-Type-Options: nosniff`` everywhere; on the HTML report pages a
``Content-Security-Policy`` that allows no script, no plug-in, no framing
and no form (the report is self-contained: inline styles and data: images
only) and ``Cache-Control: private, no-store`` (a report is station data)."""
from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

REPORT_CSP = (b"default-src 'none'; img-src 'self' data:; style-src 'self' 'unsafe-inline'; "
              b"font-src 'self' data:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")


class SecurityHeaders:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        report = scope["path"].startswith("/reports/")

        async def with_headers(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                headers = [(k, v) for k, v in msg.get("headers", [])
                           if not (report and k.lower() == b"cache-control")]
                headers.append((b"x-content-type-options", b"nosniff"))
                if report:
                    headers += [(b"content-security-policy", REPORT_CSP),
                                (b"cache-control", b"private, no-store"), (b"referrer-policy", b"no-referrer")]
                msg = {**msg, "headers": headers}
            await send(msg)

        await self.app(scope, receive, with_headers)

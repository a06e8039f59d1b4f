"""Wakes the local workers when the API accepts a job: a pure ASGI
middleware that calls ``state.wake_workers`` (set by `calsvc serve` to its
supervisor's ``wake``) after a POST answered 201 or 202. Without it an idle
worker claims the job at the end of its idle wait (CALSVC_POLL_SECONDS,
0.5 s by default), which was the largest part of a small job's upload ->
result time (README, bench_job)."""
from __future__ import annotations

import logging
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

log = logging.getLogger(__name__)


class WakeWorkersOnAccept:
    def __init__(self, app: ASGIApp, state: Any) -> None:
        self.app, self.state = app, state

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "POST":
            await self.app(scope, receive, send)
            return
        accepted = False

        async def watch(msg: Message) -> None:
            nonlocal accepted
            if msg["type"] == "http.response.start" and msg["status"] in (201, 202):
                accepted = True
            await send(msg)

        try:
            await self.app(scope, receive, watch)
        finally:
            wake = getattr(self.state, "wake_workers", None)
            if accepted and wake is not None:
                try:
                    wake()
                except OSError:  # a worker gone meanwhile: it polls when restarted
                    log.warning("could not wake the workers", exc_info=True)

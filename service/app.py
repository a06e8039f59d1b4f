"""The FastAPI app factory."""
from __future__ import annotations

import logging
import shutil
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

import anyio
from fastapi import FastAPI

from calib.io.image_header import warm_up as warm_up_image_headers
from calib.io.images import set_max_pixels
from service.body_limits import BodyLimits
from service.capture_sessions import SessionRegistry
from service.console.pages import router as console_router
from service.errors import install_error_handlers
from service.http_server import Draining
from service.routes import (
    batches,
    calibrations,
    capture_page,
    docs,
    fleet,
    followups,
    health,
    models,
    profiles,
    report_link,
    reports,
    sessions,
    stereo_exports,
)
from service.security_headers import SecurityHeaders
from service.settings import Settings
from service.worker_wakeup import WakeWorkersOnAccept
from store import open_data_dir
from store.gc import collect_garbage

log = logging.getLogger(__name__)

# while running, upload temp dirs untouched this long are leftovers (an
# upload in progress writes to its files all the time); checked this often
STALE_UPLOAD_SECONDS = 3600
CLEAN_UPLOADS_EVERY_SECONDS = 600


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app for ``settings`` (default: from the environment). The
    database is migrated and stale upload temp files are removed at start."""
    settings = settings or Settings()
    set_max_pixels(settings.max_decoded_pixels)
    conn, blobs = open_data_dir(settings.data_dir)
    conn.close()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # nothing else writes there while the server starts: every leftover goes
        _clean_stale_uploads(settings, older_than=None)
        await anyio.to_thread.run_sync(_collect_garbage, settings)
        await anyio.to_thread.run_sync(warm_up_image_headers)
        async with anyio.create_task_group() as tg:
            tg.start_soon(_clean_uploads_periodically, settings)
            yield
            tg.cancel_scope.cancel()

    app = FastAPI(title="calsvc", version="0.1.0", summary="Camera calibration service",
                  openapi_url=docs.OPENAPI, docs_url=None, redoc_url=None,  # docs pages: service.routes.docs
                  lifespan=lifespan)
    app.state.settings = settings
    app.state.blobs = blobs
    app.state.capture_sessions = SessionRegistry()
    app.state.draining = Draining()  # set by service.http_server.DrainingServer at shutdown
    install_error_handlers(app)
    app.add_middleware(BodyLimits, max_json_bytes=settings.max_json_bytes, auth_on=settings.auth == "on")
    app.add_middleware(SecurityHeaders)
    app.add_middleware(WakeWorkersOnAccept, state=app.state)  # state.wake_workers: set by `calsvc serve`
    app.include_router(health.router)
    app.include_router(docs.router)
    app.include_router(calibrations.router)
    app.include_router(models.router)
    app.include_router(reports.router)
    app.include_router(report_link.router)
    app.include_router(stereo_exports.router)
    app.include_router(followups.router)
    app.include_router(profiles.router)
    app.include_router(fleet.router)
    app.include_router(batches.router)
    app.include_router(console_router)
    app.include_router(sessions.router)
    app.include_router(capture_page.router)
    return app


def _collect_garbage(settings: Settings) -> None:
    conn, blobs = open_data_dir(settings.data_dir, apply_migrations=False)
    try:
        rep = collect_garbage(conn, blobs, older_than_seconds=STALE_UPLOAD_SECONDS)
        if rep.files_removed or rep.tmp_removed:
            log.info("gc: removed %d orphan blob(s), %d bytes, %d temp file(s)",
                     rep.files_removed, rep.bytes_removed, rep.tmp_removed)
    except Exception:  # never keep the service from starting
        log.exception("blob garbage collection failed")
    finally:
        conn.close()


async def _clean_uploads_periodically(settings: Settings) -> None:
    while True:
        await anyio.sleep(CLEAN_UPLOADS_EVERY_SECONDS)
        await anyio.to_thread.run_sync(_clean_stale_uploads, settings, STALE_UPLOAD_SECONDS)


def _clean_stale_uploads(settings: Settings, older_than: float | None) -> int:
    """Remove upload temp dirs whose newest write is older than
    ``older_than`` seconds (None: all of them). Returns how many."""
    root = settings.upload_tmp_dir
    if not root.is_dir():
        return 0
    removed = 0
    cutoff = None if older_than is None else time.time() - older_than
    for d in root.iterdir():
        try:
            if cutoff is None or _newest_mtime(d) < cutoff:
                shutil.rmtree(d, ignore_errors=True) if d.is_dir() else d.unlink()
                removed += 1
        except FileNotFoundError:
            pass
    if removed:
        log.info("removed %d leftover upload temp dir(s)", removed)
    return removed


def _newest_mtime(d: Path) -> float:
    times = [d.stat().st_mtime]
    if d.is_dir():
        for f in d.iterdir():
            try:
                times.append(f.stat().st_mtime)
            except FileNotFoundError:
                pass
    return max(times)

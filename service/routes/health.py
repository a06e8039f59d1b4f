"""/healthz: the service can take jobs (database reachable and migrated,
and a worker alive when workers are expected)."""
from __future__ import annotations

import os
import shutil
import socket

from fastapi import APIRouter

from service.deps import BlobsDep, ConnDep, SettingsDep
from service.errors import ApiError, ErrorResponse
from service.schemas import Health
from store.migrate import applied_versions, list_migrations
from store.workers import live_workers

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health, responses={503: {"model": ErrorResponse}})
def healthz(conn: ConnDep, settings: SettingsDep, blobs: BlobsDep) -> dict:
    """``status`` is "degraded" (still 200: jobs are taken) when stored files
    were found damaged or the storage is low on space; ``problems`` says
    what. ``workers`` counts worker processes that are alive (a worker on
    this host whose process is gone is not counted, whatever its row says)."""
    applied = applied_versions(conn)
    expected = {m.version for m in list_migrations()}
    if not expected <= applied:
        raise ApiError(503, "unavailable", "database not migrated", {"missing": sorted(expected - applied)})
    workers = [w for w in live_workers(conn, within_seconds=max(3 * settings.lease_seconds, 10.0))
               if _process_alive(w.host, w.pid)]
    if settings.require_workers and not workers:
        raise ApiError(503, "unavailable", "no worker process is alive yet")
    problems = [f"damaged blob {sha[:12]}...: {why}" for sha, why in sorted(blobs.damaged.items())]
    free = shutil.disk_usage(settings.data_dir).free
    if free < settings.min_free_bytes:
        problems.append(f"low storage: {free} bytes free in the data dir (minimum {settings.min_free_bytes})")
    return {"status": "degraded" if problems else "ok", "workers": len(workers),
            "schema_version": max(applied, default=0), "problems": problems}


def _process_alive(host: str, pid: int) -> bool:
    if host != socket.gethostname():
        return True  # another machine's worker: its heartbeat is all we know
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True

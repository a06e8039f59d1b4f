"""/api/v1/batches: batch jobs on the worker queue. ``POST`` with a JSON
body re-runs the stored calibrations a filter selects; ``POST`` with a
multipart ``archive`` (.tar or .zip, one folder per camera serial) submits
one calibration per folder. ``GET /{id}``: progress, jobs, summary."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse
from pydantic import ValidationError

from service.auth import ReadKey, SubmitKey
from service.batches import (
    BATCHES,
    BatchRequest,
    batch_summary_item,
    batch_view,
    counts_for,
    start_rerun_batch,
    visible_batch,
)
from service.deps import ConnDep, SettingsDep
from service.errors import ApiError, ErrorResponse
from service.routes.calibrations import time_param
from service.strict_query import STRICT_QUERY
from store.batches import list_batches

router = APIRouter(prefix=BATCHES, tags=["batches"], dependencies=[STRICT_QUERY])
_ERRORS = {s: {"model": ErrorResponse} for s in (401, 403, 404, 409, 413, 415, 422)}


@router.post("", status_code=202, responses=_ERRORS, summary="Start a batch: re-runs by filter, or an archive",
             openapi_extra={"requestBody": {"content": {
                 "application/json": {"schema": BatchRequest.model_json_schema()},
                 "multipart/form-data": {"schema": {"type": "object", "required": ["archive"], "properties": {
                     "archive": {"type": "string", "format": "binary",
                                 "description": ".tar or .zip: one folder per camera serial (mono images, or "
                                                "cam0/ and cam1/)"},
                     "config": {"type": "string", "description": "CalibrationConfig JSON for every job"}}}}}}})
async def create_batch_route(request: Request, settings: SettingsDep, principal: SubmitKey) -> JSONResponse:
    from starlette.concurrency import run_in_threadpool

    from store import connect

    ctype = request.headers.get("content-type", "")
    if ctype.startswith("multipart/form-data"):
        from service.batch_archive import start_archive_batch

        batch_id, total = await start_archive_batch(request, settings, principal)
    elif ctype.startswith("application/json"):
        try:
            body = BatchRequest.model_validate_json(await request.body())
        except ValidationError as e:
            errors = [{k: v for k, v in x.items() if k in ("loc", "msg", "type")} for x in e.errors()]
            where = ".".join(str(p) for p in errors[0]["loc"]) if errors else "body"
            raise ApiError(422, "invalid_request", f"{where}: {errors[0]['msg'] if errors else 'invalid'}",
                           errors) from None
        since, until = time_param("filter.since", body.filter.since), time_param("filter.until", body.filter.until)

        def _run() -> tuple[str, int]:
            conn = connect(settings.db_url)
            try:
                return start_rerun_batch(conn, principal, body, max_attempts=settings.max_attempts,
                                         since=since, until=until)
            finally:
                conn.close()

        batch_id, total = await run_in_threadpool(_run)
    else:
        raise ApiError(415, "unsupported_media_type", "send application/json (re-runs by filter) or "
                       "multipart/form-data with an `archive` file")
    return JSONResponse({"id": batch_id, "status": "queued", "total": total}, status_code=202,
                        headers={"Location": f"{BATCHES}/{batch_id}"})


@router.get("", responses=_ERRORS, summary="Batches, newest first")
def batches(conn: ConnDep, principal: ReadKey, limit: Annotated[int, Query(ge=1, le=200)] = 50) -> dict:
    items = list_batches(conn, principal.station_filter, limit)
    counts = counts_for(conn, items)
    return {"items": [batch_summary_item(b, counts[b.id]) for b in items]}


@router.get("/{batch_id}", responses=_ERRORS, summary="A batch: progress, jobs, verdicts before/after")
def batch(batch_id: str, conn: ConnDep, principal: ReadKey) -> dict:
    return batch_view(conn, visible_batch(conn, batch_id, principal))

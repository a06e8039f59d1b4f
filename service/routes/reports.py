"""/reports/{id}: the HTML report (rendered on the first request and then
kept, service.report_cache) plus its extra sections."""
from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse

from service.auth import principal_of, visible_job
from service.deps import BlobsDep, ConnDep, SettingsDep
from service.errors import ApiError, ErrorResponse, not_found
from service.report_cache import ReportUnavailable, report_html
from service.report_links import report_secret, verify_report_token
from store.jobs import get_job
from store.results import get_result, report_sections

router = APIRouter(tags=["reports"])
_BODY_END = re.compile(r"</body\s*>", re.IGNORECASE)


@router.get("/reports/{job_id}", response_class=HTMLResponse, summary="The HTML report of a job",
            responses={s: {"model": ErrorResponse} for s in (401, 403, 404)})
def get_report(job_id: str, request: Request, conn: ConnDep, blobs: BlobsDep, settings: SettingsDep,
               token: Annotated[str | None, Query(max_length=200, description="signed link token "
                                                  "(from the report-link route) instead of an API key")] = None,
               ) -> HTMLResponse:
    """Opens with an API key (read scope) or with ``?token=`` of a signed link."""
    if token is not None:
        if not verify_report_token(report_secret(request), job_id, token):
            raise ApiError(401, "invalid_link", "this report link is invalid or has expired; "
                           "ask for a new one (GET /api/v1/calibrations/{id}/report-link)")
        job = get_job(conn, job_id)
        if job is None:
            raise not_found("calibration", job_id)
    else:
        principal = principal_of(request, conn, settings.auth)
        if not principal.has("read"):
            raise ApiError(403, "missing_scope", "this API key lacks the 'read' scope", {"required": "read"})
        job = visible_job(conn, job_id, principal)
    result = get_result(conn, job_id) if job.status == "succeeded" else None
    if result is None:
        if job.status == "failed":
            raise ApiError(404, "report_unavailable", f"calibration {job_id!r} failed: {job.error_message}",
                           {"status": job.status, "error_code": job.error_code})
        raise ApiError(404, "report_not_ready", f"calibration {job_id!r} is {job.status}; "
                       "its report appears when it succeeds", {"status": job.status})
    try:
        html = report_html(conn, blobs, result)
    except ReportUnavailable as e:
        raise ApiError(404, "report_unavailable", f"no report for calibration {job_id!r}: {e}",
                       {"status": job.status}) from None
    extra = "".join(h for _, h in report_sections(conn, job_id))
    if extra:
        ends = list(_BODY_END.finditer(html))
        html = html[: ends[-1].start()] + extra + html[ends[-1].start():] if ends else html + extra
    return HTMLResponse(html)

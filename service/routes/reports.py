"""/reports/{id}: the stored HTML report plus its extra sections."""
from __future__ import annotations

import re

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from store.jobs import get_job
from store.results import get_result, report_sections

from ..deps import BlobsDep, ConnDep
from ..errors import ApiError, ErrorResponse, not_found

router = APIRouter(tags=["reports"])
_BODY_END = re.compile(r"</body\s*>", re.IGNORECASE)


@router.get("/reports/{job_id}", response_class=HTMLResponse, summary="The HTML report of a job",
            responses={404: {"model": ErrorResponse}})
def get_report(job_id: str, conn: ConnDep, blobs: BlobsDep) -> HTMLResponse:
    job = get_job(conn, job_id)
    if job is None:
        raise not_found("calibration", job_id)
    result = get_result(conn, job_id) if job.status == "succeeded" else None
    if result is None:
        if job.status == "failed":
            raise ApiError(404, "report_unavailable", f"calibration {job_id!r} failed: {job.error_message}",
                           {"status": job.status, "error_code": job.error_code})
        raise ApiError(404, "report_not_ready", f"calibration {job_id!r} is {job.status}; "
                       "its report appears when it succeeds", {"status": job.status})
    if result.report_sha256 is None:
        raise ApiError(404, "report_unavailable", f"no report for calibration {job_id!r}: "
                       f"{result.report_error or 'not rendered'}", {"status": job.status})
    html = blobs.read_bytes(result.report_sha256).decode()
    extra = "".join(h for _, h in report_sections(conn, job_id))
    if extra:
        ends = list(_BODY_END.finditer(html))
        html = html[: ends[-1].start()] + extra + html[ends[-1].start():] if ends else html + extra
    return HTMLResponse(html)

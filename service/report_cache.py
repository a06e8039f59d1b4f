"""The HTML report of a calibration, rendered on its first request from the
figures the job stored (report.inputs) and the job's input images, then
kept as a blob so later requests read it back (docs/result_schema.md,
"Report")."""
from __future__ import annotations

import logging
import threading
import time

from store.blobs import BlobStore
from store.db import Conn
from store.jobs import job_inputs
from store.results import StoredResult, cache_report, get_result

log = logging.getLogger(__name__)

_locks_guard = threading.Lock()
_locks: dict[str, threading.Lock] = {}


class ReportUnavailable(Exception):
    """The job has no report and none can be rendered (the reason)."""


def report_html(conn: Conn, blobs: BlobStore, result: StoredResult) -> str:
    """The report page of ``result``'s job: the cached one, or rendered now
    (one render per job at a time in this process; a concurrent request
    waits and reads the cached page). ReportUnavailable with the reason."""
    if result.report_sha256 is not None:
        return blobs.read_verified(result.report_sha256).decode()
    if result.report_inputs_sha256 is None:
        raise ReportUnavailable(result.report_error or "not rendered")
    with _job_lock(result.job_id):
        fresh = get_result(conn, result.job_id)
        if fresh is not None and fresh.report_sha256 is not None:
            return blobs.read_verified(fresh.report_sha256).decode()
        if fresh is not None and fresh.report_error is not None:
            raise ReportUnavailable(fresh.report_error)
        return _render_and_cache(conn, blobs, fresh or result)


def _render_and_cache(conn: Conn, blobs: BlobStore, result: StoredResult) -> str:
    from report.inputs import unpack_report_inputs
    from report.render import render_report

    t0 = time.perf_counter()
    assert result.report_inputs_sha256 is not None
    try:
        figures = unpack_report_inputs(blobs.read_verified(result.report_inputs_sha256))
        images = {(i.camera, i.name): blobs.read_verified(i.sha256)
                  for i in job_inputs(conn, result.job_id) if i.kind == "image"}
        html = render_report(figures, images)
    except Exception as e:  # the calibration is still good without its report
        log.exception("report of %s: rendering failed", result.job_id)
        why = f"report rendering failed: {type(e).__name__}: {e}"
        cache_report(conn, result.job_id, result.attempt, sha256=None, error=why)
        raise ReportUnavailable(why) from None
    data = html.encode()
    sha = blobs.put_bytes(data)
    cache_report(conn, result.job_id, result.attempt, sha256=sha, size_bytes=len(data))
    log.info("report of %s rendered in %.2f s", result.job_id, time.perf_counter() - t0)
    return html


def _job_lock(job_id: str) -> threading.Lock:
    with _locks_guard:
        if len(_locks) > 256:  # forget idle locks of reports rendered long ago
            for k in [k for k, lk in _locks.items() if not lk.locked()]:
                del _locks[k]
        return _locks.setdefault(job_id, threading.Lock())

"""Follow-up jobs: jobs that start from a stored calibration:

- ``POST /api/v1/calibrations/{id}/rerun`` (JSON ``{"config": {partial}}``):
  re-solve the stored images/corners with changed options;
- ``POST|GET /api/v1/calibrations/{id}/stereo-error-model``;
- ``POST /api/v1/calibrations/{id}/selfcal``: the result is a new
  calibration version of the rig;
- ``GET /api/v1/calibrations/{id}/followups`` (also at the older
  ``.../derived``): a job's parent, follow-up jobs and rig versions.

Every POST answers 202 with the new job's id and ``Location``, like a submit.
"""
from __future__ import annotations

import uuid
from typing import Any
from urllib.parse import parse_qs

from fastapi import APIRouter, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field, ValidationError
from starlette.concurrency import run_in_threadpool

from service.auth import ReadKey, SubmitKey, visible_job
from service.deps import BlobsDep, ConnDep, SettingsDep
from service.errors import ApiError, ErrorResponse
from service.followup_submit import PAIR_FIELDS, submit_error_model, submit_rerun, submit_selfcal
from service.presenters import API, iso
from service.schemas import Accepted
from service.upload import Upload, receive_multipart
from store import connect
from store.followups import children, job_kind, latest_error_model, version_info

router = APIRouter(prefix=API, tags=["follow-ups"])
_ERRORS = {s: {"model": ErrorResponse} for s in (401, 403, 404, 409, 413, 415, 422)}


class RerunRequest(BaseModel):
    config: dict[str, Any] = Field(default_factory=dict, description="the config keys to change, merged over the "
                                   "parent's config (nested objects key by key), e.g. "
                                   '{"lensmodel": "LENSMODEL_OPENCV4"} or {"subset": {"method": "mcm"}}')


def _accepted(job_id: str) -> JSONResponse:
    return JSONResponse({"id": job_id, "status": "queued"}, status_code=202, headers={"Location": f"{API}/{job_id}"})


@router.post("/{job_id}/rerun", status_code=202, response_model=Accepted, responses=_ERRORS,
             openapi_extra={"requestBody": {"required": False, "content": {"application/json": {
                 "schema": RerunRequest.model_json_schema()}}}},
             summary="Re-run a stored calibration with changed options (no upload, no re-detection)")
async def rerun(job_id: str, request: Request, settings: SettingsDep, principal: SubmitKey) -> JSONResponse:
    """The key is checked (by the dependency) before the body is read; the
    body is read up to ``max_json_bytes`` (413 past it)."""
    raw = await read_json_body(request, settings.max_json_bytes)
    try:
        body = RerunRequest.model_validate_json(raw or b"{}")
    except ValidationError as e:
        raise RequestValidationError(e.errors(include_url=False)) from None

    def work() -> str:
        conn = connect(settings.db_url)
        try:
            parent = visible_job(conn, job_id, principal)
            return submit_rerun(conn, parent, body.config, max_attempts=settings.max_attempts)
        finally:
            conn.close()

    return _accepted(await run_in_threadpool(work))


async def read_json_body(request: Request, limit: int) -> bytes:
    """The request body (JSON or none), at most ``limit`` bytes: 413 past it,
    415 for another media type."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise ApiError(413, "payload_too_large", f"request body exceeds the limit of {limit} bytes",
                       {"max_json_bytes": limit}, headers={"Connection": "close"})
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > limit:
            raise ApiError(413, "payload_too_large", f"request body exceeds the limit of {limit} bytes",
                           {"max_json_bytes": limit}, headers={"Connection": "close"})
    if body.strip() and ctype not in ("application/json", ""):
        raise ApiError(415, "unsupported_media_type", "expected an application/json body")
    return bytes(body)


def _multipart_body(files: dict[str, str]) -> dict[str, Any]:
    props: dict[str, Any] = {"options": {"type": "string", "description": "options JSON object"}}
    for name, desc in files.items():
        props[name] = {"type": "array", "items": {"type": "string", "format": "binary"}, "description": desc}
    return {"requestBody": {"required": False, "content": {"multipart/form-data": {"schema": {
        "type": "object", "properties": props}}}}}


async def _receive(request: Request, settings: Any, file_fields: set[str]) -> Upload | None:
    """The multipart upload; a url-encoded form with only ``options``; or
    None for an empty body."""
    ctype = request.headers.get("content-type", "")
    if not ctype.startswith("multipart/form-data"):
        body = b""
        async for chunk in request.stream():
            body += chunk
            if len(body) > settings.max_config_bytes:
                raise ApiError(413, "field_too_large", f"request body exceeds {settings.max_config_bytes} bytes")
        if not body.strip():
            return None
        if not ctype.startswith("application/x-www-form-urlencoded"):
            raise ApiError(415, "unsupported_media_type", "expected a multipart/form-data body (or none)")
        form = parse_qs(body.decode("utf-8", "replace"), keep_blank_values=True)
        unexpected = sorted(set(form) - {"options"})
        if unexpected or len(form.get("options", [])) > 1:
            raise ApiError(422, "invalid_request", f"unexpected form field(s) {unexpected or ['options (twice)']}")
        return Upload({k: v[0] for k, v in form.items()}, [], settings.upload_tmp_dir / f"empty-{uuid.uuid4().hex}")
    return await receive_multipart(
        request, settings.upload_tmp_dir, max_bytes=settings.max_upload_bytes, max_files=settings.max_files,
        max_field_bytes=settings.max_config_bytes, file_fields=file_fields, text_fields={"options"},
        max_file_bytes=settings.max_file_bytes, min_free_bytes=settings.min_free_bytes)


async def _submit_multipart(request: Request, settings: Any, blobs: Any, principal: Any, job_id: str,
                            file_fields: set[str], fn: Any) -> JSONResponse:
    def visible() -> None:  # before receiving any file: no uploads for an id the caller cannot see
        conn = connect(settings.db_url)
        try:
            visible_job(conn, job_id, principal)
        finally:
            conn.close()

    await run_in_threadpool(visible)
    upload = await _receive(request, settings, file_fields)
    if upload is None:  # no body: an empty upload (its temp dir is never created)
        upload = Upload({}, [], settings.upload_tmp_dir / f"empty-{uuid.uuid4().hex}")

    def work() -> str:
        conn = connect(settings.db_url)
        try:
            parent = visible_job(conn, job_id, principal)
            return fn(conn, blobs, parent, upload, max_attempts=settings.max_attempts)
        finally:
            conn.close()

    try:
        new_id = await run_in_threadpool(work)
    finally:
        upload.cleanup()
    return _accepted(new_id)


@router.post("/{job_id}/stereo-error-model", status_code=202, response_model=Accepted, responses=_ERRORS,
             openapi_extra=_multipart_body({"left": "scene images of camera 0", "right": "scene images of camera 1 "
                                            "(paired with left by name, else order); none: the calibration's "
                                            "own image pairs are used"}),
             summary="Compute the stereo error model of a calibrated rig")
async def post_error_model(job_id: str, request: Request, settings: SettingsDep, blobs: BlobsDep,
                           principal: SubmitKey) -> JSONResponse:
    return await _submit_multipart(request, settings, blobs, principal, job_id, PAIR_FIELDS, submit_error_model)


@router.get("/{job_id}/stereo-error-model", responses=_ERRORS,
            summary="The newest stereo error model of a calibration (the document JSON)")
def get_error_model(job_id: str, conn: ConnDep, principal: ReadKey) -> JSONResponse:
    cal = visible_job(conn, job_id, principal)
    if cal.mode != "stereo":
        raise ApiError(422, "not_stereo", f"calibration {job_id!r} is a mono calibration: it has no stereo "
                       "error model", {"mode": cal.mode})
    found = latest_error_model(conn, job_id)
    if found is None:
        pending = [c["id"] for c in children(conn, job_id)
                   if c["kind"] == "stereo_error_model" and c["status"] in ("queued", "running")]
        raise ApiError(404, "no_error_model", f"calibration {job_id!r} has no stereo error model yet"
                       + ("; one is being computed" if pending else
                          f" (POST {API}/{job_id}/stereo-error-model)"), {"pending_jobs": pending})
    sem_job, doc, created = found
    return JSONResponse(doc, headers={"X-Calsvc-Job": sem_job, "X-Calsvc-Created": iso(created) or "",
                                      "Link": f'<{API}/{sem_job}>; rel="via"'})


@router.post("/{job_id}/selfcal", status_code=202, response_model=Accepted, responses=_ERRORS,
             openapi_extra=_multipart_body({"correspondences": "a u_l,v_l,u_r,v_r table (CSV, px; rectified, or "
                                            "raw with options.coords = \"raw\")",
                                            "left": "or: left images (rectified with options.pairs_rectified)",
                                            "right": "and right images"}),
             summary="Stereo self-calibration: re-estimate the rig's relative orientation (new version)")
async def post_selfcal(job_id: str, request: Request, settings: SettingsDep, blobs: BlobsDep,
                       principal: SubmitKey) -> JSONResponse:
    return await _submit_multipart(request, settings, blobs, principal, job_id, PAIR_FIELDS | {"correspondences"},
                                   submit_selfcal)


@router.get("/{job_id}/followups", responses=_ERRORS,
            summary="A job's parent, its follow-up jobs, and the rig's calibration versions")
@router.get("/{job_id}/derived", responses=_ERRORS, include_in_schema=False)
def get_followups(job_id: str, conn: ConnDep, principal: ReadKey) -> dict[str, Any]:
    job = visible_job(conn, job_id, principal)
    kind, parent_id = job_kind(conn, job_id) or ("calibration", None)
    kids = [{"id": c["id"], "kind": c["kind"], "status": c["status"], "created_at": iso(c["created_at"]),
             "links": {"self": f"{API}/{c['id']}", "report": f"/reports/{c['id']}"}}
            for c in children(conn, job_id)]
    versions = version_info(conn, job_id)
    for v in versions["versions"]:
        v["links"] = {"self": f"{API}/{v['job_id']}", "models": [f"{API}/{v['job_id']}/model/{i}" for i in (0, 1)]}
        if "created_at" in v:
            v["created_at"] = iso(v["created_at"])
    if job.mode != "stereo":
        versions = None
    return {"id": job.id, "kind": kind, "parent_id": parent_id,
            "parent": f"{API}/{parent_id}" if parent_id else None, "children": kids, "versions": versions}


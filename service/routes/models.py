"""/api/v1/calibrations/{id}/model/{camera}: the mrcal .cameramodel, or an
export; /api/v1/calibrations/{id}/corners: the detected corners. Downloads
carry an ETag (If-None-Match -> 304), Cache-Control and a file name with the
job id, camera, serial and format, and answer HEAD (service.downloads)."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from calib.io.exports import export_filename
from service.auth import ReadKey, visible_job
from service.deps import BlobsDep, ConnDep
from service.downloads import blob_download, bytes_download
from service.errors import ApiError, ErrorResponse, not_found
from service.exports import EXPORTS, export_model
from service.presenters import API
from service.strict_query import STRICT_QUERY
from store.jobs import JobRecord
from store.results import StoredResult, get_result

router = APIRouter(prefix=API, tags=["models"], dependencies=[STRICT_QUERY])

FORMAT_QUERY = Query(description="the file format: the mrcal .cameramodel (default) or an export",
                     json_schema_extra={"enum": list(EXPORTS)})
ROSTOPIC_QUERY = Query(max_length=200, description="kalibr: the camera's rostopic (default /camN/image_raw)")
_DOWNLOAD = {"headers": {"ETag": {"description": "sha256 of the body, quoted", "schema": {"type": "string"}},
                         "Content-Disposition": {"schema": {"type": "string"}}}}


def succeeded_result(conn, job: JobRecord) -> StoredResult:
    """The stored result of a succeeded job (409 ``not_ready`` otherwise)."""
    if job.status != "succeeded":
        raise ApiError(409, "not_ready", f"calibration {job.id!r} is {job.status}; downloads exist once it succeeded",
                       {"status": job.status})
    result = get_result(conn, job.id)
    if result is None:
        raise ApiError(409, "not_ready", f"calibration {job.id!r} has no stored result", {"status": job.status})
    return result


def serial_of(job: JobRecord, camera: int) -> str | None:
    return job.camera_serials[camera] if camera < len(job.camera_serials) and job.camera_serials[camera] else None


@router.get("/{job_id}/model/{camera}", summary="Download a camera model",
                  responses={200: {"content": {"text/plain": {}, "application/x-yaml": {}}, **_DOWNLOAD},
                             304: {"description": "not modified (If-None-Match matched the ETag)"},
                             **{s: {"model": ErrorResponse} for s in (401, 403, 404, 409, 422)}})
def get_model(job_id: str, camera: int, request: Request, conn: ConnDep, blobs: BlobsDep, principal: ReadKey,
              format: Annotated[str, FORMAT_QUERY] = "cameramodel",
              rostopic: Annotated[str | None, ROSTOPIC_QUERY] = None) -> Response:
    job = visible_job(conn, job_id, principal)
    if format not in EXPORTS:
        raise ApiError(422, "unsupported_format", f"unknown format {format!r}; one of {list(EXPORTS)}",
                       {"format": format, "allowed": list(EXPORTS)})
    result = succeeded_result(conn, job)
    if camera not in result.models:
        raise not_found("camera", str(camera))
    serial = serial_of(job, camera)
    media_type = EXPORTS[format][0]
    if format == "cameramodel":
        return blob_download(request, blobs, result.models[camera], media_type,
                             export_filename("cameramodel", camera, serial, job_id=job.id))
    cams = result.document.get("cameras") or []
    cam_doc = cams[camera] if camera < len(cams) else {}
    d = export_model(format, blobs.read_verified(result.models[camera]).decode(), cam_doc, job_id=job.id,
                     camera=camera, serial=serial, rostopic=rostopic)
    return bytes_download(request, d.body, d.media_type, d.filename)


@router.get("/{job_id}/corners", summary="The detected corners as mrcal corners.vnl",
                  responses={200: {"content": {"text/plain": {}}, **_DOWNLOAD},
                             304: {"description": "not modified (If-None-Match matched the ETag)"},
                             **{s: {"model": ErrorResponse} for s in (401, 403, 404, 409)}})
def get_corners(job_id: str, request: Request, conn: ConnDep, blobs: BlobsDep, principal: ReadKey) -> Response:
    job = visible_job(conn, job_id, principal)
    result = succeeded_result(conn, job)
    if result.corners_sha256 is None:
        raise not_found("corners of calibration", job_id)
    return blob_download(request, blobs, result.corners_sha256, "text/plain; charset=utf-8",
                         f"{job.id}-corners.vnl")


# HEAD answers the same headers without the body (not in the spec: a body-less error answer
# would read as a malformed one to generic clients)
router.add_api_route("/{job_id}/model/{camera}", get_model, methods=["HEAD"], include_in_schema=False)
router.add_api_route("/{job_id}/corners", get_corners, methods=["HEAD"], include_in_schema=False)

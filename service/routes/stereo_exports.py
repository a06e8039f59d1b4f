"""/api/v1/calibrations/{id}/stereo: the rig's calibration in the formats a
stereo consumer reads (OpenCV FileStorage R/T/E/F/R1/R2/P1/P2/Q, ROS
camera_info per camera, Kalibr camchain), with the download conventions of
service.downloads."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from service.auth import ReadKey, visible_job
from service.deps import BlobsDep, ConnDep
from service.downloads import bytes_download
from service.errors import ApiError, ErrorResponse
from service.exports import STEREO_FORMATS, export_stereo
from service.presenters import API
from service.routes.models import succeeded_result
from service.strict_query import STRICT_QUERY

router = APIRouter(prefix=API, tags=["models"], dependencies=[STRICT_QUERY])


@router.get("/{job_id}/stereo", summary="Download the stereo rig calibration",
                  responses={200: {"content": {"application/x-yaml": {}, "application/zip": {}},
                                   "description": "ros without camera: a zip of the two camera_info files"},
                             304: {"description": "not modified (If-None-Match matched the ETag)"},
                             **{s: {"model": ErrorResponse} for s in (401, 403, 404, 409, 422)}})
def get_stereo(job_id: str, request: Request, conn: ConnDep, blobs: BlobsDep, principal: ReadKey,
               format: Annotated[str, Query(description="the rig file format",
                                            json_schema_extra={"enum": list(STEREO_FORMATS)})] = "opencv-yaml",
               camera: Annotated[int | None, Query(ge=0, le=1, description="ros: the camera_info file of camera "
                                                   "0 or 1 (default: both, zipped)")] = None,
               rostopic: Annotated[list[str] | None, Query(max_length=2, description="kalibr: cam0's then cam1's "
                                                           "rostopic (default /cam0/image_raw, /cam1/image_raw)")]
               = None) -> Response:
    job = visible_job(conn, job_id, principal)
    if format not in STEREO_FORMATS:
        raise ApiError(422, "unsupported_format", f"unknown format {format!r}; one of {list(STEREO_FORMATS)}",
                       {"format": format, "allowed": list(STEREO_FORMATS)})
    if camera is not None and format != "ros":
        raise ApiError(422, "invalid_request", "camera= picks one file of the ros pair; "
                       f"{format} is one file for the rig", {"format": format})
    if rostopic is not None and (format != "kalibr" or len(rostopic) != 2):
        raise ApiError(422, "invalid_request", "rostopic= is for format kalibr, given twice (cam0's, cam1's)",
                       {"format": format, "rostopic": rostopic})
    result = succeeded_result(conn, job)
    stereo = result.document.get("stereo") or None
    if stereo is None or not {0, 1} <= set(result.models):
        raise ApiError(409, "not_stereo", f"calibration {job_id!r} is not a stereo calibration")
    texts = [blobs.read_verified(result.models[i]).decode() for i in (0, 1)]
    cams = result.document.get("cameras") or [{}, {}]
    d = export_stereo(format, texts, [cams[0], cams[1]], job_id=job.id, serials=job.camera_serials,
                      rms=stereo.get("rms_px"), camera=camera, rostopics=rostopic)
    return bytes_download(request, d.body, d.media_type, d.filename)


# HEAD answers the same headers without the body (not in the spec: a body-less error answer
# would read as a malformed one to generic clients)
router.add_api_route("/{job_id}/stereo", get_stereo, methods=["HEAD"], include_in_schema=False)

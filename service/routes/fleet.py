"""Fleet API: ``GET /api/v1/cameras/{serial}`` (every calibration version
of a camera or rig, newest first), ``.../drift`` (projection difference
between two versions vs their combined uncertainty) and its maps, and
``GET /api/v1/fleet`` (line and station statistics, outliers)."""
from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse, Response

from service.auth import ReadKey
from service.deps import BlobsDep, ConnDep
from service.errors import ErrorResponse
from service.fleet_views import DriftCache, drift_map, drift_of, fleet_stats, parse_imagersize, versions_of
from service.routes.calibrations import time_param
from service.strict_query import STRICT_QUERY

router = APIRouter(prefix="/api/v1", tags=["fleet"], dependencies=[STRICT_QUERY])
_ERRORS = {s: {"model": ErrorResponse} for s in (401, 403, 404, 409, 422)}
SERIAL = Annotated[str, "a camera serial"]
VERSION_QUERY = Query(max_length=64, description="a calibration (job) id of this camera")


def drift_cache(request: Request) -> DriftCache:
    state = request.app.state
    if getattr(state, "drift_cache", None) is None:
        state.drift_cache = DriftCache()
    return state.drift_cache


@router.get("/cameras/{serial}", responses=_ERRORS, summary="Every calibration version of a camera, newest first")
def camera_history(serial: str, conn: ConnDep, principal: ReadKey) -> dict:
    """``{"serial", "versions": [{"id": job id, "created_at", "station",
    "verdict", "cameras": [{figures}], ...}]}``; 404 for an unknown serial
    or one of another station."""
    return {"serial": serial, "versions": versions_of(conn, serial, principal)}


@router.get("/cameras/{serial}/drift", responses=_ERRORS,
            summary="Drift of a camera between two calibration versions (default: first vs latest)")
def camera_drift_view(serial: str, request: Request, conn: ConnDep, blobs: BlobsDep, principal: ReadKey,
                      from_: Annotated[str | None, Query(alias="from", max_length=64)] = None,
                      to: Annotated[str | None, VERSION_QUERY] = None) -> dict:
    """mrcal.projection_diff statistics over the ROI (median, p95, max px),
    the combined projection uncertainty of the two calibrations and
    ``significant`` (difference larger than that uncertainty); ``cameras``
    per camera (a rig: both, top-level ``significant`` true when any is),
    ``rig``: baseline (mm) and rotation (deg) change; ``map``: the PNG."""
    doc, _ = drift_of(conn, blobs, drift_cache(request), serial, principal, from_, to)
    return doc


@router.get("/cameras/{serial}/drift/map.png", responses={200: {"content": {"image/png": {}}}, **_ERRORS},
            summary="The difference map of a drift (PNG)")
def camera_drift_map(serial: str, request: Request, conn: ConnDep, blobs: BlobsDep, principal: ReadKey,
                     from_: Annotated[str | None, Query(alias="from", max_length=64)] = None,
                     to: Annotated[str | None, VERSION_QUERY] = None,
                     camera: Annotated[int, Query(ge=0, le=1)] = 0) -> Response:
    _, drifts = drift_of(conn, blobs, drift_cache(request), serial, principal, from_, to)
    return Response(drift_map(drifts, camera), media_type="image/png",
                    headers={"Cache-Control": "private, max-age=3600"})


@router.get("/fleet", responses=_ERRORS, summary="Line and station statistics, outliers")
def fleet(conn: ConnDep, principal: ReadKey,
          station: Annotated[str | None, Query(max_length=200)] = None,
          since: Annotated[str | None, Query(max_length=64, description="ISO 8601 or Unix seconds")] = None,
          until: Annotated[str | None, Query(max_length=64)] = None,
          lensmodel: Annotated[str | None, Query(max_length=200)] = None,
          imagersize: Annotated[str | None, Query(max_length=20, description="WIDTHxHEIGHT, e.g. 1280x720")] = None,
          group_by: Annotated[Literal["station", "day"], Query()] = "station") -> JSONResponse:
    """Per group: counts, pass rate, failing gates by frequency, median and
    MAD of fx, fy, cx, cy, RMS, MPE; ``outliers``: cameras more than 3.5
    robust z from their group's median. A station key sees its station."""
    # the document holds only JSON types already: skip FastAPI's generic encoder (~5x json.dumps on it)
    return JSONResponse(fleet_stats(conn, principal, station=station, since=time_param("since", since),
                       until=time_param("until", until), lensmodel=lensmodel,
                       imagersize=parse_imagersize(imagersize), group_by=group_by))

"""/api/v1/sessions: live capture. Create a session, stream frames (each
answered with its fate and the session state: views, coverage, MPE,
uncertainty, verdict, the next pose, done), follow it (GET, SSE), finish it
into an ordinary calibration job, or abandon it."""
from __future__ import annotations

import json
import time
from collections.abc import AsyncIterator
from typing import Annotated, Any

import anyio
import numpy as np
from fastapi import APIRouter, Body, Header, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool

from calib.capture.frame_checks import FrameLimits
from calib.errors import ImageError
from calib.io.images import decode_gray
from service.auth import Principal, ReadKey, SubmitKey, check_station_claim
from service.capture_sessions import API, SessionRegistry, new_solver, session_state, session_view
from service.deps import BlobsDep, ConnDep, SettingsDep
from service.errors import ApiError, ErrorResponse, not_found
from service.job_config import resolve_config
from service.settings import Settings
from service.strict_query import STRICT_QUERY
from service.upload import fsync_file, receive_multipart
from store import connect
from store.blobs import BlobStore
from store.jobs import NewInput, NewJob, create_job
from store.sessions import (
    FrameRow,
    SessionRow,
    create_session,
    end_session,
    expire_idle,
    get_session,
    mark_finished,
    record_frame,
    session_frames,
)

router = APIRouter(prefix=API, tags=["sessions"], dependencies=[STRICT_QUERY])

_ERRORS = {s: {"model": ErrorResponse} for s in (401, 403, 404, 409, 413, 415, 422, 429)}
FRAME_FIELDS = {"image", "cam0", "cam1"}


class CaptureOptions(BaseModel):
    """Frame-check limits of a session (calib.capture.frame_checks.FrameLimits)."""

    model_config = ConfigDict(extra="forbid")
    max_blur_px: float = Field(FrameLimits.max_blur_px, gt=0)
    min_corner_fraction: float = Field(FrameLimits.min_corner_fraction, ge=0, le=1)
    min_pose_change: float = Field(FrameLimits.min_pose_change, ge=0, le=1)


class NewSession(BaseModel):
    model_config = ConfigDict(extra="forbid")
    config: dict[str, Any] | None = None
    profile: str | None = Field(None, max_length=200)
    capture: CaptureOptions = Field(default_factory=CaptureOptions)


def registry(request: Request) -> SessionRegistry:
    reg = getattr(request.app.state, "capture_sessions", None)
    if reg is None:
        reg = request.app.state.capture_sessions = SessionRegistry()
    return reg


def _visible(conn, session_id: str, principal: Principal, settings: Settings) -> SessionRow:
    """The session if it exists and the caller may see it (404 either way),
    expired first when idle too long."""
    row = get_session(conn, session_id)
    if row is None or not principal.can_see(row):  # type: ignore[arg-type]  # has .station like a JobRecord
        raise not_found("session", session_id)
    if row.status == "open" and row.updated_at < time.time() - settings.session_idle_seconds:
        end_session(conn, session_id, "expired")
        row = get_session(conn, session_id)
        assert row is not None
    return row


def _require_open(row: SessionRow) -> None:
    if row.status != "open":
        raise ApiError(409, f"session_{row.status}", f"session {row.id!r} is {row.status}",
                       {"status": row.status, "job_id": row.job_id})


@router.post("", status_code=201, responses=_ERRORS, summary="Start a live capture session")
def create(request: Request, conn: ConnDep, settings: SettingsDep, principal: SubmitKey,
           body: Annotated[NewSession, Body()]) -> JSONResponse:
    """Body: ``{"config": CalibrationConfig, "capture": {limits}}``; mono or
    stereo by ``config.mode``. Answers 201 with the session and its first state."""
    explicit = dict(body.config or {})
    if body.profile is not None:
        explicit["profile"] = body.profile
    check_station_claim(principal, json.dumps(explicit))
    # the same resolution as a submitted job: the profile's keys, the request's on top
    config = resolve_config(conn, explicit, principal.profile)
    if config.backend != "mrcal":
        raise ApiError(422, "invalid_config", "capture sessions solve with the mrcal backend (the uncertainty "
                       "and next-pose guidance need its covariance)")
    expire_idle(conn, settings.session_idle_seconds)
    options = body.capture.model_dump()
    solver = new_solver(config.model_dump(mode="json"), options)
    station = principal.submit_station if principal.submit_station is not None else config.station
    sid = create_session(conn, mode=config.mode, config=config.model_dump(mode="json"), options=options,
                         station=station, state=session_state(solver))
    registry(request).lock(sid)
    row = get_session(conn, sid)
    assert row is not None
    return JSONResponse(session_view(row, settings.session_idle_seconds), status_code=201,
                        headers={"Location": f"{API}/{sid}"})


@router.get("/{session_id}", responses=_ERRORS, summary="A capture session and its state")
def read(session_id: str, conn: ConnDep, settings: SettingsDep, principal: ReadKey) -> dict:
    return session_view(_visible(conn, session_id, principal, settings), settings.session_idle_seconds)


@router.post("/{session_id}/frames", responses=_ERRORS,
             summary="One frame: 'image' (mono) or 'cam0' + 'cam1' (stereo); answers its fate and the state")
async def add_frame(session_id: str, request: Request, settings: SettingsDep, blobs: BlobsDep,
                    principal: SubmitKey) -> dict:
    conn = connect(settings.db_url)
    try:
        row = await run_in_threadpool(_visible, conn, session_id, principal, settings)
    finally:
        conn.close()
    _require_open(row)
    if row.frames >= settings.session_max_frames:
        raise ApiError(429, "too_many_frames", f"session {session_id!r} has received the most frames a session "
                       f"may ({settings.session_max_frames}); finish it or start another",
                       {"max_frames": settings.session_max_frames})
    upload = await receive_multipart(
        request, settings.upload_tmp_dir, max_bytes=2 * settings.max_file_bytes + 65536, max_files=2,
        max_field_bytes=1024, file_fields=FRAME_FIELDS, text_fields=set(), max_file_bytes=settings.max_file_bytes)
    try:
        files = _frame_files(row.mode, upload)
        return await run_in_threadpool(_process_frame, settings, blobs, registry(request), session_id, files)
    finally:
        upload.cleanup()


def _frame_files(mode: str, upload) -> list:
    image, cam0, cam1 = (upload.files_of(f) for f in ("image", "cam0", "cam1"))
    if mode == "mono":
        if cam0 or cam1 or len(image) != 1:
            raise ApiError(422, "invalid_request", "a mono session takes exactly one file in the 'image' field")
        return image
    if image or len(cam0) != 1 or len(cam1) != 1:
        raise ApiError(422, "stereo_needs_pair", "a stereo session takes one 'cam0' and one 'cam1' file per frame",
                       {"image": len(image), "cam0": len(cam0), "cam1": len(cam1)})
    return [cam0[0], cam1[0]]


def _process_frame(settings: Settings, blobs: BlobStore, reg: SessionRegistry, session_id: str,
                   files: list) -> dict:
    """Blocking: decode, check sizes, detect + solve under the session's
    lock, store blobs then the frame rows and state."""
    grays = []
    for ci, f in enumerate(files):
        try:
            grays.append(decode_gray(f.tmp_path.read_bytes(), f.name))
        except ImageError as e:
            raise ApiError(422, "invalid_image", e.message, {"image": f.name, "camera": ci}) from None
    conn = connect(settings.db_url)
    try:
        with reg.lock(session_id):
            row = get_session(conn, session_id)
            assert row is not None
            _require_open(row)
            if row.frames >= settings.session_max_frames:
                raise ApiError(429, "too_many_frames", f"session {session_id!r} has received the most frames "
                               f"a session may ({settings.session_max_frames})",
                               {"max_frames": settings.session_max_frames})
            solver = reg.solver(row, lambda: session_frames(conn, session_id))
            for ci, g in enumerate(grays):
                size = (int(g.shape[1]), int(g.shape[0]))
                want = solver.frame_sizes[ci]
                if want is not None and want != size:
                    raise ApiError(422, "frame_size_mismatch", f"camera {ci}: frame is {size[0]}x{size[1]}, the "
                                   f"session's first frame was {want[0]}x{want[1]}",
                                   {"camera": ci, "size": list(size), "expected": list(want)})
            for ci, g in enumerate(grays):
                solver.frame_sizes[ci] = solver.frame_sizes[ci] or (int(g.shape[1]), int(g.shape[0]))
            names = [_frame_name(solver, ci, f.name) for ci, f in enumerate(files)]
            t0 = time.perf_counter()
            ans = solver.add_frame(names, grays)
            answer_ms = 1e3 * (time.perf_counter() - t0)
            accepted_rows = None
            if ans.accepted:
                idx = solver.views - 1
                accepted_rows = []
                for ci, (f, c) in enumerate(zip(files, ans.checks, strict=True)):
                    fsync_file(f.tmp_path)
                    blobs.adopt(f.tmp_path, f.sha256)
                    corners = [[None, None] if not np.isfinite(p[0]) else [float(p[0]), float(p[1])]
                               for p in c.view.corners_px]
                    w, h = solver.frame_sizes[ci] or (0, 0)
                    accepted_rows.append(FrameRow(idx, ci, names[ci], f.sha256, f.size, w, h, corners))
            state = session_state(solver)
            size0 = solver.frame_sizes[0]
            if not record_frame(conn, session_id, state=state, frames=solver.frames, views=solver.views,
                                size=size0, accepted=accepted_rows):
                reg.drop(session_id)
                raise ApiError(409, "session_ended", f"session {session_id!r} ended while the frame was processed")
    except BaseException:
        # the in-memory solver may be ahead of the database: rebuild it next time
        if "ans" in locals() and "state" not in locals():
            reg.drop(session_id)
        raise
    finally:
        conn.close()
    return {
        "accepted": ans.accepted, "reason": ans.reason, "message": ans.message, "frame": solver.frames,
        "checks": [{"camera": ci, "reason": c.reason, "blur_px": c.blur_px, "seen": c.seen,
                    "pose_change": c.pose_change} for ci, c in enumerate(ans.checks)],
        "timings_ms": {**ans.timings_ms, "answer": answer_ms}, "state": state,
    }


def _frame_name(solver, camera: int, name: str) -> str:
    """The stored name of an accepted image: the client's, prefixed by the
    view index when the session already holds one of that name."""
    held = {v.name for v in solver.cameras[camera].views}
    return name if name not in held else f"{solver.views:04d}_{name}"


@router.post("/{session_id}/finish", status_code=202, responses=_ERRORS,
             summary="Turn the accepted frames into a calibration job (202 with the job id)")
def finish(request: Request, session_id: str, conn: ConnDep, settings: SettingsDep, principal: SubmitKey
           ) -> JSONResponse:
    reg = registry(request)
    with reg.lock(session_id):
        row = _visible(conn, session_id, principal, settings)
        _require_open(row)
        frames = session_frames(conn, session_id)
        views = len({f.idx for f in frames})
        if views < 3:
            raise ApiError(409, "too_few_views", f"session {session_id!r} holds {views} accepted view(s); "
                           "a calibration needs at least 3", {"views": views})
        cfg = dict(row.config)
        if row.mode == "stereo":
            cfg["pairing"] = "order"  # frames are stored paired, in order
        inputs = [NewInput(camera=f.camera, idx=f.idx, kind="image", name=f.name, sha256=f.sha256,
                           size_bytes=f.size_bytes, width=f.width, height=f.height) for f in frames]
        job = NewJob(mode=row.mode, input_kind="images", config=cfg, inputs=inputs, station=row.station,
                     camera_serials=list(cfg.get("camera_serials") or []), max_attempts=settings.max_attempts,
                     idempotency_scope="capture-session", idempotency_key=session_id, request_sha256=session_id)
        job_id, _ = create_job(conn, job)  # the same job again if an earlier finish stopped half-way
        mark_finished(conn, session_id, job_id)
        reg.drop(session_id)
    return JSONResponse({"id": job_id, "job_id": job_id, "status": "queued", "session": session_id,
                         "views": views}, status_code=202, headers={"Location": f"/api/v1/calibrations/{job_id}"})


@router.delete("/{session_id}", status_code=204, responses=_ERRORS, summary="Abandon a session (frames dropped)")
def abandon(request: Request, session_id: str, conn: ConnDep, settings: SettingsDep,
            principal: SubmitKey) -> Response:
    reg = registry(request)
    with reg.lock(session_id):
        row = _visible(conn, session_id, principal, settings)
        _require_open(row)
        end_session(conn, session_id, "abandoned")
        reg.drop(session_id)
    return Response(status_code=204)


@router.get("/{session_id}/events", responses={200: {"content": {"text/event-stream": {}}}, **_ERRORS},
            summary="Server-sent events: the session state after every change until it ends")
async def events(session_id: str, request: Request, settings: SettingsDep, principal: ReadKey,
                 last_event_id: Annotated[str | None, Header(max_length=40)] = None) -> StreamingResponse:
    """``state`` events (the session view; id = the session's version) and a
    final ``end`` event once it is finished, abandoned or expired."""
    conn = connect(settings.db_url)
    try:
        await run_in_threadpool(_visible, conn, session_id, principal, settings)
    except BaseException:
        conn.close()
        raise
    try:
        after = int(last_event_id) if last_event_id is not None else -1
    except ValueError:
        after = -1

    async def stream() -> AsyncIterator[str]:
        try:
            yield "retry: 2000\n\n"
            last, last_sent = after, time.monotonic()
            while True:
                row = await run_in_threadpool(_visible, conn, session_id, principal, settings)
                if row.version > last:
                    kind = "end" if row.status != "open" else "state"
                    data = json.dumps(session_view(row, settings.session_idle_seconds))
                    yield f"id: {row.version}\nevent: {kind}\ndata: {data}\n\n"
                    last, last_sent = row.version, time.monotonic()
                if row.status != "open":
                    return
                if time.monotonic() - last_sent > settings.sse_keepalive_seconds:
                    yield ": keep-alive\n\n"
                    last_sent = time.monotonic()
                await anyio.sleep(settings.sse_poll_seconds)
                if await request.is_disconnected():
                    return
        finally:
            conn.close()

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})

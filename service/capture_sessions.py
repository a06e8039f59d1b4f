"""The service side of live capture sessions: the in-process registry of
solver states (calib.capture.session.CaptureSession, one per open session,
rebuilt from the stored corners after a restart), the per-session lock
that serialises frames, and the JSON views of a session.

A session is served by the process that holds its solver state; the
embedded default runs one server process, so that is always this one."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from calib.capture.frame_checks import FrameLimits
from calib.capture.session import CaptureSession
from calib.config import CalibrationConfig
from calib.types import ViewObservation
from store.sessions import FrameRow, SessionRow

API = "/api/v1/sessions"


class SessionRegistry:
    """session id -> (lock, CaptureSession)."""

    def __init__(self) -> None:
        self._guard = threading.Lock()
        self._locks: dict[str, threading.Lock] = {}
        self._live: dict[str, CaptureSession] = {}

    def lock(self, session_id: str) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(session_id, threading.Lock())

    def solver(self, row: SessionRow, load_frames: Callable[[], list[FrameRow]]) -> CaptureSession:
        """The live solver of ``row`` (caller holds its lock): cached, or
        rebuilt from its stored frames (``load_frames()``, read only then:
        a cached solver's frame answer does not re-read every held view)."""
        s = self._live.get(row.id)
        if s is None:
            frames = load_frames()
            s = new_solver(row.config, row.options)
            ncam = len(s.cameras)
            views: list[list[ViewObservation]] = [[] for _ in range(ncam)]
            for f in frames:
                c = np.array([[np.nan, np.nan] if p is None or p[0] is None else p for p in f.corners], float)
                views[f.camera].append(ViewObservation(f.name, (f.width, f.height), c))
            st = row.state or {}
            s.restore(views, row.frames, st.get("rejected", {}))
            s.frame_sizes = [(int(x[0]), int(x[1])) if x else None for x in st.get("frame_sizes", [None] * ncam)]
            self._live[row.id] = s
        return s

    def drop(self, session_id: str) -> None:
        with self._guard:
            self._live.pop(session_id, None)
            self._locks.pop(session_id, None)


def new_solver(config: dict[str, Any], options: dict[str, Any]) -> CaptureSession:
    return CaptureSession(CalibrationConfig.model_validate(config), FrameLimits(**options))


def session_state(s: CaptureSession) -> dict[str, Any]:
    """The stored/served state: the solver's state plus the frame sizes."""
    st = s.state()
    st["frame_sizes"] = [list(x) if x else None for x in s.frame_sizes]
    return st


def session_view(row: SessionRow, idle_seconds: float) -> dict[str, Any]:
    """GET /api/v1/sessions/{id}."""
    return {
        "id": row.id, "status": row.status, "mode": row.mode, "station": row.station, "config": row.config,
        "capture": row.options, "frames": row.frames, "views": row.views, "job_id": row.job_id,
        "created_at": _iso(row.created_at), "updated_at": _iso(row.updated_at),
        "expires_at": _iso(row.updated_at + idle_seconds) if row.status == "open" else None,
        "finished_at": _iso(row.finished_at), "version": row.version, "state": row.state,
        "links": {"self": f"{API}/{row.id}", "frames": f"{API}/{row.id}/frames", "events": f"{API}/{row.id}/events",
                  "finish": f"{API}/{row.id}/finish", "operator": f"/capture#session={row.id}",
                  "job": None if row.job_id is None else f"/api/v1/calibrations/{row.job_id}"},
    }


def _iso(t: float | None) -> str | None:
    if t is None:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int((t % 1) * 1e6):06d}Z"

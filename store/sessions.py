"""Capture session rows (migration 0006): a session, its accepted frames
(blob digests + detected corners), its last state, and its end (finished
into a calibration job, abandoned, or expired after an idle time).

States: open -> finished | abandoned | expired. Abandoning or expiring
deletes the frame rows (their blobs become unreferenced and garbage
collection removes them); a finished session keeps them and the job's
inputs reference the same blobs.
"""
from __future__ import annotations

import json
import sqlite3
import time
import uuid
from dataclasses import dataclass
from typing import Any

from store.db import Conn, write_tx

OPEN = "open"
ENDED = ("finished", "abandoned", "expired")


@dataclass(frozen=True)
class SessionRow:
    id: str
    station: str | None
    mode: str
    config: dict[str, Any]
    options: dict[str, Any]
    status: str
    width: int | None
    height: int | None
    frames: int
    views: int
    state: dict[str, Any] | None
    version: int
    job_id: str | None
    created_at: float
    updated_at: float
    finished_at: float | None


@dataclass(frozen=True)
class FrameRow:
    """One camera image of an accepted frame. corners: (N, 2) list, None = unseen."""

    idx: int
    camera: int
    name: str
    sha256: str
    size_bytes: int
    width: int
    height: int
    corners: list[list[float | None]]


def _row(r: sqlite3.Row) -> SessionRow:
    return SessionRow(r["id"], r["station"], r["mode"], json.loads(r["config"]), json.loads(r["options"]),
                      r["status"], r["width"], r["height"], r["frames"], r["views"],
                      None if r["state"] is None else json.loads(r["state"]), r["version"], r["job_id"],
                      r["created_at"], r["updated_at"], r["finished_at"])


def create_session(conn: Conn, *, mode: str, config: dict[str, Any], options: dict[str, Any],
                   station: str | None, state: dict[str, Any], now: float | None = None) -> str:
    now = time.time() if now is None else now
    sid = uuid.uuid4().hex
    with write_tx(conn):
        conn.execute("INSERT INTO capture_sessions (id, station, mode, config, options, state, version,"
                     " created_at, updated_at) VALUES (?, ?, ?, ?, ?, ?, 1, ?, ?)",
                     (sid, station, mode, json.dumps(config), json.dumps(options), json.dumps(state), now, now))
    return sid


def get_session(conn: Conn, session_id: str) -> SessionRow | None:
    r = conn.execute("SELECT * FROM capture_sessions WHERE id = ?", (session_id,)).fetchone()
    return None if r is None else _row(r)


def session_frames(conn: Conn, session_id: str) -> list[FrameRow]:
    rows = conn.execute("SELECT * FROM capture_frames WHERE session_id = ? ORDER BY idx, camera",
                        (session_id,)).fetchall()
    return [FrameRow(r["idx"], r["camera"], r["name"], r["sha256"], r["size_bytes"], r["width"], r["height"],
                     json.loads(r["corners"])) for r in rows]


def record_frame(conn: Conn, session_id: str, *, state: dict[str, Any], frames: int, views: int,
                 size: tuple[int, int] | None, accepted: list[FrameRow] | None, now: float | None = None) -> bool:
    """Store one received frame's outcome: the new state and counters, the
    first frame's size, and (accepted) its camera images. Only while the
    session is open; returns False when it no longer is."""
    now = time.time() if now is None else now
    with write_tx(conn):
        cur = conn.execute(
            "UPDATE capture_sessions SET state = ?, frames = ?, views = ?, version = version + 1, updated_at = ?,"
            " width = COALESCE(width, ?), height = COALESCE(height, ?) WHERE id = ? AND status = 'open'",
            (json.dumps(state), frames, views, now, None if size is None else size[0],
             None if size is None else size[1], session_id))
        if cur.rowcount != 1:
            return False
        for f in accepted or []:
            conn.execute("INSERT INTO blobs (sha256, size_bytes, created_at) VALUES (?, ?, ?)"
                         " ON CONFLICT (sha256) DO NOTHING", (f.sha256, f.size_bytes, now))
            conn.execute("INSERT INTO capture_frames (session_id, idx, camera, name, sha256, size_bytes, width,"
                         " height, corners) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                         (session_id, f.idx, f.camera, f.name, f.sha256, f.size_bytes, f.width, f.height,
                          json.dumps(f.corners)))
    return True


def mark_finished(conn: Conn, session_id: str, job_id: str, now: float | None = None) -> bool:
    """open -> finished with its job; False when the session was not open."""
    now = time.time() if now is None else now
    with write_tx(conn):
        cur = conn.execute("UPDATE capture_sessions SET status = 'finished', job_id = ?, finished_at = ?,"
                           " updated_at = ?, version = version + 1 WHERE id = ? AND status = 'open'",
                           (job_id, now, now, session_id))
    return cur.rowcount == 1


def end_session(conn: Conn, session_id: str, status: str, now: float | None = None) -> bool:
    """open -> abandoned | expired, deleting its frame rows; False when it was not open."""
    assert status in ("abandoned", "expired")
    now = time.time() if now is None else now
    with write_tx(conn):
        cur = conn.execute("UPDATE capture_sessions SET status = ?, finished_at = ?, updated_at = ?,"
                           " version = version + 1 WHERE id = ? AND status = 'open'",
                           (status, now, now, session_id))
        if cur.rowcount == 1:
            conn.execute("DELETE FROM capture_frames WHERE session_id = ?", (session_id,))
    return cur.rowcount == 1


def expire_idle(conn: Conn, idle_seconds: float, now: float | None = None) -> list[str]:
    """Expire every open session idle for more than ``idle_seconds``; their ids."""
    now = time.time() if now is None else now
    ids = [r[0] for r in conn.execute("SELECT id FROM capture_sessions WHERE status = 'open' AND updated_at < ?",
                                      (now - idle_seconds,)).fetchall()]
    return [sid for sid in ids if end_session(conn, sid, "expired", now)]

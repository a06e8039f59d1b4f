"""Web console sign-ins (migration fleet): a session row per sign-in with an
expiry; sign-out ends it on the server. A session acts for its API key, so
revoking the key ends its sessions too (service.console checks the key)."""
from __future__ import annotations

import secrets
import time

from store.db import Conn, write_tx


def start_session(conn: Conn, key_id: str, lifetime_s: float, now: float | None = None) -> str:
    now = time.time() if now is None else now
    sid = secrets.token_hex(16)
    with write_tx(conn):
        conn.execute("DELETE FROM console_sessions WHERE expires_at < ?", (now - 86400,))
        conn.execute("INSERT INTO console_sessions (id, key_id, created_at, expires_at) VALUES (?, ?, ?, ?)",
                     (sid, key_id, now, now + lifetime_s))
    return sid


def session_key(conn: Conn, sid: str, now: float | None = None) -> str | None:
    """The key id of a live session (not ended, not expired), or None."""
    now = time.time() if now is None else now
    row = conn.execute("SELECT key_id FROM console_sessions WHERE id = ? AND ended_at IS NULL AND expires_at > ?",
                       (sid, now)).fetchone()
    return None if row is None else row[0]


def end_session(conn: Conn, sid: str, now: float | None = None) -> None:
    now = time.time() if now is None else now
    with write_tx(conn):
        conn.execute("UPDATE console_sessions SET ended_at = ? WHERE id = ? AND ended_at IS NULL", (now, sid))

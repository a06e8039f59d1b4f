"""Station API keys: create (token returned once), list, revoke, and look a
bearer token up. Tokens are ``secrets.token_urlsafe(32)`` (256 random bits);
only their sha256 is stored, so a copy of the database holds no usable key.

The lookup goes through the UNIQUE index on the digest and then compares the
digests with :func:`hmac.compare_digest`: what an attacker can time is the
index search over sha256 values of tokens they cannot choose, never a
prefix match of the token itself.
"""
from __future__ import annotations

import hashlib
import hmac
import secrets
import time
from dataclasses import dataclass
from typing import Any

from store.db import Conn, write_tx

SCOPES = ("submit", "read", "fleet", "admin")  # fleet: read every station (fleet console, statistics)


@dataclass(frozen=True)
class ApiKey:
    id: str
    station: str | None
    scopes: frozenset[str]
    label: str
    created_at: float
    revoked_at: float | None
    profile: str | None = None  # default acceptance profile of the key's jobs ("NAME" or "NAME@N")

    @property
    def admin(self) -> bool:
        return "admin" in self.scopes

    def has(self, scope: str) -> bool:
        """An admin key holds every scope."""
        return self.admin or scope in self.scopes


def token_digest(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def parse_scopes(text: str | list[str] | tuple[str, ...]) -> frozenset[str]:
    """``"submit,read"`` -> {"submit", "read"}; ValueError on an unknown or empty set."""
    items = text.split(",") if isinstance(text, str) else list(text)
    scopes = frozenset(s.strip() for s in items if s.strip())
    bad = sorted(scopes - set(SCOPES))
    if bad:
        raise ValueError(f"unknown scope(s) {bad}; known: {list(SCOPES)}")
    if not scopes:
        raise ValueError("a key needs at least one scope")
    return scopes


def create_key(conn: Conn, *, station: str | None, scopes: frozenset[str] | str,
               label: str = "", now: float | None = None, profile: str | None = None) -> tuple[ApiKey, str]:
    """Create a key; returns (key row, the token). The token is not stored and
    cannot be recovered. A key without ``admin`` must belong to a station.
    ``profile``: the acceptance profile its jobs use when their config names
    none (checked to exist by the caller)."""
    scopes = parse_scopes(scopes) if isinstance(scopes, str) else parse_scopes(sorted(scopes))
    if station is not None and not station.strip():
        raise ValueError("station must not be empty")
    if station is None and "admin" not in scopes:
        raise ValueError("a key without the admin scope needs a station")
    now = time.time() if now is None else now
    token = secrets.token_urlsafe(32)
    key_id = secrets.token_hex(6)
    with write_tx(conn):
        conn.execute("INSERT INTO api_keys (id, token_sha256, station, scopes, label, created_at, profile)"
                     " VALUES (?, ?, ?, ?, ?, ?, ?)",
                     (key_id, token_digest(token), station, ",".join(sorted(scopes)), label, now, profile))
    return ApiKey(key_id, station, scopes, label, now, None, profile), token


def lookup_token(conn: Conn, token: str) -> ApiKey | None:
    """The live (not revoked) key of ``token``, or None."""
    digest = token_digest(token)
    row = conn.execute("SELECT * FROM api_keys WHERE token_sha256 = ?", (digest,)).fetchone()
    if row is None or not hmac.compare_digest(row["token_sha256"], digest) or row["revoked_at"] is not None:
        return None
    return _key(row)


def list_keys(conn: Conn, *, include_revoked: bool = True) -> list[ApiKey]:
    sql = "SELECT * FROM api_keys" + ("" if include_revoked else " WHERE revoked_at IS NULL")
    return [_key(r) for r in conn.execute(sql + " ORDER BY created_at, id")]


def revoke_key(conn: Conn, key_id: str, now: float | None = None) -> bool:
    """Revoke a key at once (its next request answers 401). False if unknown
    or already revoked."""
    now = time.time() if now is None else now
    with write_tx(conn):
        cur = conn.execute("UPDATE api_keys SET revoked_at = ? WHERE id = ? AND revoked_at IS NULL", (now, key_id))
    return cur.rowcount == 1


def _key(row: Any) -> ApiKey:
    return ApiKey(id=row["id"], station=row["station"], scopes=frozenset(row["scopes"].split(",")),
                  label=row["label"], created_at=row["created_at"], revoked_at=row["revoked_at"],
                  profile=row["profile"])


def get_key(conn: Conn, key_id: str) -> ApiKey | None:
    """The live (not revoked) key with id ``key_id``, or None."""
    row = conn.execute("SELECT * FROM api_keys WHERE id = ?", (key_id,)).fetchone()
    return None if row is None or row["revoked_at"] is not None else _key(row)

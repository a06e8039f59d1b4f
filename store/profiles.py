"""Acceptance profiles: named, versioned sets of job config keys (board,
lens model, gates, ...) that a job names with ``config.profile``.

A profile is never changed in place: storing a different config under a
name adds the next version, and every older version stays readable, so a
job that recorded ``name@version`` can always be traced to the exact keys
it was judged by. Storing the same config as the newest version again adds
nothing (it answers that version). The config itself is validated by the
caller (the service validates it as a job config); this module only keeps it.
"""
from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass
from typing import Any

from store.db import Conn, write_tx

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")
MAX_DESCRIPTION_CHARS = 2000


@dataclass(frozen=True)
class Profile:
    """One version of a profile. ``config``: the profile's config keys (JSON object)."""

    name: str
    version: int
    config: dict[str, Any]
    description: str
    created_by: str | None
    created_at: float


def check_name(name: str) -> str:
    """``name`` if it is a valid profile name (letters, digits, ``._-``, at most
    100 characters, starting with a letter or digit); ValueError otherwise."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise ValueError(f"invalid profile name {name!r}: use letters, digits, '.', '_' or '-' "
                         "(at most 100 characters, starting with a letter or digit)")
    return name


def parse_ref(ref: str) -> tuple[str, int | None]:
    """``"name"`` -> (name, None) (the newest version); ``"name@3"`` -> (name, 3).
    ValueError for anything else."""
    if not isinstance(ref, str):
        raise ValueError(f"a profile reference is a string 'name' or 'name@version', got {type(ref).__name__}")
    name, at, version = ref.partition("@")
    check_name(name)
    if not at:
        return name, None
    if not version.isdigit() or int(version) < 1 or len(version) > 9:
        raise ValueError(f"invalid profile version in {ref!r}: expected name@N with N >= 1")
    return name, int(version)


def put_profile(conn: Conn, name: str, config: dict[str, Any], *, description: str = "",
                created_by: str | None = None, now: float | None = None) -> tuple[Profile, bool]:
    """Store ``config`` as the next version of ``name`` (version 1 for a new
    name). Returns (that version, True), or (the newest version, False) when
    its config and description are the same as ``config`` and ``description``."""
    check_name(name)
    if len(description) > MAX_DESCRIPTION_CHARS:
        raise ValueError(f"description longer than {MAX_DESCRIPTION_CHARS} characters")
    now = time.time() if now is None else now
    text = _canonical(config)
    with write_tx(conn):
        row = conn.execute("SELECT * FROM profiles WHERE name = ? ORDER BY version DESC LIMIT 1", (name,)).fetchone()
        if row is not None and _canonical(json.loads(row["config"])) == text and row["description"] == description:
            return _profile(row), False
        version = 1 if row is None else int(row["version"]) + 1
        conn.execute("INSERT INTO profiles (name, version, config, description, created_by, created_at)"
                     " VALUES (?, ?, ?, ?, ?, ?)", (name, version, text, description, created_by, now))
    return Profile(name, version, json.loads(text), description, created_by, now), True


def get_profile(conn: Conn, name: str, version: int | None = None) -> Profile | None:
    """Version ``version`` of ``name`` (the newest when None), or None."""
    if version is None:
        row = conn.execute("SELECT * FROM profiles WHERE name = ? ORDER BY version DESC LIMIT 1", (name,)).fetchone()
    else:
        row = conn.execute("SELECT * FROM profiles WHERE name = ? AND version = ?", (name, version)).fetchone()
    return None if row is None else _profile(row)


def list_profiles(conn: Conn) -> list[Profile]:
    """The newest version of every profile, by name."""
    rows = conn.execute(
        "SELECT p.* FROM profiles p JOIN (SELECT name, MAX(version) AS version FROM profiles GROUP BY name) n"
        " ON p.name = n.name AND p.version = n.version ORDER BY p.name").fetchall()
    return [_profile(r) for r in rows]


def profile_versions(conn: Conn, name: str) -> list[Profile]:
    """Every version of ``name``, oldest first ([] for an unknown name)."""
    rows = conn.execute("SELECT * FROM profiles WHERE name = ? ORDER BY version", (name,)).fetchall()
    return [_profile(r) for r in rows]


def _canonical(config: dict[str, Any]) -> str:
    return json.dumps(config, sort_keys=True, separators=(",", ":"))


def _profile(row: Any) -> Profile:
    return Profile(name=row["name"], version=int(row["version"]), config=json.loads(row["config"]),
                   description=row["description"], created_by=row["created_by"], created_at=row["created_at"])

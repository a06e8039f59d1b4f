"""Acceptance profiles in a real SQLite file: a change is a new version,
old versions stay readable, the same config again adds nothing."""
from __future__ import annotations

from pathlib import Path

import pytest

from store import open_data_dir
from store.db import Conn
from store.profiles import get_profile, list_profiles, parse_ref, profile_versions, put_profile

A = {"board": "chessboard:9x6:0.025", "gates": {"mpe_px": 1.0}}
B = {"board": "chessboard:9x6:0.025", "gates": {"mpe_px": 0.5}}


@pytest.fixture
def conn(tmp_path: Path) -> Conn:
    c, _ = open_data_dir(tmp_path / "data")
    yield c
    c.close()


def test_versions(conn: Conn) -> None:
    p1, created1 = put_profile(conn, "line3", A, description="first", now=100.0)
    assert (p1.version, created1) == (1, True)
    same, created = put_profile(conn, "line3", {"gates": {"mpe_px": 1.0}, "board": A["board"]}, description="first")
    assert (same.version, created) == (1, False)  # key order does not make a new version
    p2, created2 = put_profile(conn, "line3", B, description="tighter", now=200.0)
    assert (p2.version, created2) == (2, True)
    put_profile(conn, "other", A)
    # the old version is unchanged and still readable
    old = get_profile(conn, "line3", 1)
    assert old is not None and old.config == A and old.description == "first" and old.created_at == 100.0
    newest = get_profile(conn, "line3")
    assert newest is not None and newest.version == 2 and newest.config == B
    assert get_profile(conn, "line3", 3) is None and get_profile(conn, "nope") is None
    assert [p.version for p in profile_versions(conn, "line3")] == [1, 2]
    assert [(p.name, p.version) for p in list_profiles(conn)] == [("line3", 2), ("other", 1)]
    # a description change alone is a new version too (what a version says must not change)
    p3, created3 = put_profile(conn, "line3", B, description="tighter, reviewed")
    assert (p3.version, created3) == (3, True)


def test_names_and_refs(conn: Conn) -> None:
    for bad in ("", "a b", "-x", "x@1", "a/b", "x" * 101):
        with pytest.raises(ValueError):
            put_profile(conn, bad, A)
    assert conn.execute("SELECT COUNT(*) FROM profiles").fetchone()[0] == 0
    assert parse_ref("line3") == ("line3", None)
    assert parse_ref("line-3.a_b@12") == ("line-3.a_b", 12)
    for bad in ("line3@", "line3@0", "line3@x", "line3@-1", "@2", "a@1@2"):
        with pytest.raises(ValueError):
            parse_ref(bad)

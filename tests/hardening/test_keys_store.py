"""store.keys on a real SQLite file: tokens are 256-bit, stored as sha256
only, looked up exactly, revocable; scopes are validated."""
from __future__ import annotations

import base64
import hashlib
from pathlib import Path

import pytest

from store import open_data_dir
from store.keys import create_key, list_keys, lookup_token, parse_scopes, revoke_key, token_digest


@pytest.fixture
def conn(tmp_path: Path):
    c, _ = open_data_dir(tmp_path / "d")
    yield c
    c.close()


def test_token_is_256_bits_and_only_its_digest_is_stored(conn) -> None:
    key, token = create_key(conn, station="S1", scopes="submit,read", label="line 3")
    assert len(base64.urlsafe_b64decode(token + "=")) == 32
    row = conn.execute("SELECT * FROM api_keys WHERE id = ?", (key.id,)).fetchone()
    assert row["token_sha256"] == hashlib.sha256(token.encode()).hexdigest() == token_digest(token)
    assert token not in [str(v) for v in tuple(row)]
    found = lookup_token(conn, token)
    assert found is not None and found.id == key.id and found.station == "S1"
    assert found.scopes == {"submit", "read"} and not found.admin and found.has("read") and not found.has("admin")


def test_lookup_is_exact(conn) -> None:
    _, token = create_key(conn, station="S1", scopes="read")
    for wrong in (token[:-1], token + "x", token.upper(), "", " " + token):
        assert lookup_token(conn, wrong) is None


def test_revoke(conn) -> None:
    key, token = create_key(conn, station="S1", scopes="read")
    assert revoke_key(conn, key.id)
    assert lookup_token(conn, token) is None
    assert not revoke_key(conn, key.id) and not revoke_key(conn, "nope")
    assert [k.revoked_at is not None for k in list_keys(conn)] == [True]
    assert list_keys(conn, include_revoked=False) == []


def test_admin_holds_every_scope(conn) -> None:
    key, token = create_key(conn, station=None, scopes="admin")
    k = lookup_token(conn, token)
    assert k.admin and k.has("submit") and k.has("read") and k.station is None


def test_scope_and_station_validation(conn) -> None:
    assert parse_scopes(" read , submit ") == {"read", "submit"}
    with pytest.raises(ValueError, match="unknown scope"):
        parse_scopes("read,write")
    with pytest.raises(ValueError, match="at least one"):
        parse_scopes(",")
    with pytest.raises(ValueError, match="needs a station"):
        create_key(conn, station=None, scopes="submit,read")
    with pytest.raises(ValueError, match="empty"):
        create_key(conn, station="  ", scopes="read")
    assert list_keys(conn) == []

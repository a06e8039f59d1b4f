"""API keys and station isolation against a real `calsvc serve`:

- every route of our own OpenAPI document but /healthz answers 401 without a
  key, with a made-up key, and with a revoked key (single error shape and
  ``WWW-Authenticate: Bearer``);
- a missing scope is 403 ``missing_scope``;
- another station's job is 404 with the same body as an id that does not
  exist (no enumeration), on every job route; lists show only own jobs;
- signed report links open the report without a key, only for their job,
  and not after tampering or expiry;
- only sha256 digests of tokens are stored.
"""
from __future__ import annotations

import re
import uuid

import httpx
import pytest

from service.report_links import sign_report_token, verify_report_token
from store.db import connect_data_dir, db_path, dialect
from tests.hardening.conftest import (
    BOARD,
    Server,
    assert_error_shape,
    calsvc,
    create_key,
    image_files,
    left_images,
    submit,
    wait_done,
)

# /capture is the static operator page: it holds no data and reads its key from the
# URL fragment, every request it makes is keyed (tests/service/test_capture_sessions.py).
OPEN_PATHS = {"/healthz", "/capture"}


@pytest.fixture(scope="module")
def jobs(keyed_server: Server, datasets) -> dict[str, dict]:
    """A finished job of station A and one of station B (5 real images each)."""
    out = {}
    for role, start in (("a", 0), ("b", 5)):
        with keyed_server.client(role) as c:
            r = submit(c, image_files(left_images(datasets, 5, start)), {"board": BOARD})
            assert r.status_code == 202, r.text
            out[role] = wait_done(c, r.json()["id"])
            assert out[role]["status"] == "succeeded", out[role]
    return out


def _routes(server: Server) -> list[tuple[str, str]]:
    with server.client("admin") as c:
        spec = c.get("/api/v1/openapi.json").json()
    return [(m.upper(), p) for p, ops in spec["paths"].items() for m in ops if p not in OPEN_PATHS]


def _fill(path: str, job_id: str) -> str:
    return re.sub(r"\{(\w+)\}", lambda m: "0" if m.group(1) == "camera" else job_id, path)


def test_every_route_needs_a_key(keyed_server: Server, jobs) -> None:
    routes = _routes(keyed_server)
    assert ("POST", "/api/v1/calibrations") in routes and ("GET", "/reports/{job_id}") in routes
    revoked = create_key(keyed_server.data_dir, "submit,read", "station-A")
    out = calsvc("keys", "list", "--data-dir", str(keyed_server.data_dir), "--json", cwd=keyed_server.data_dir.parent)
    import json
    rid = [json.loads(line)["id"] for line in out.stdout.splitlines()][-1]
    calsvc("keys", "revoke", rid, "--data-dir", str(keyed_server.data_dir), cwd=keyed_server.data_dir.parent)
    bad_headers = [{}, {"Authorization": "Bearer " + "x" * 43}, {"Authorization": "Basic dXNlcjpwYXNz"},
                   {"Authorization": "Bearer"}, {"Authorization": f"Bearer {revoked}"}]
    jid = jobs["a"]["id"]
    for method, path in routes:
        for headers in bad_headers:
            r = httpx.request(method, keyed_server.url + _fill(path, jid), headers=headers, timeout=30)
            err = assert_error_shape(r, 401, "unauthorized")
            assert r.headers.get("www-authenticate", "").startswith("Bearer"), (method, path)
            assert jid not in err["message"]
    assert httpx.get(keyed_server.url + "/healthz", timeout=10).status_code == 200


def test_missing_scope_is_403(keyed_server: Server, jobs, datasets) -> None:
    with keyed_server.client("a_read") as c:
        assert c.get(f"/api/v1/calibrations/{jobs['a']['id']}").status_code == 200
        assert_error_shape(submit(c, image_files(left_images(datasets, 3))), 403, "missing_scope")
        assert_error_shape(c.post(f"/api/v1/calibrations/{jobs['a']['id']}/cancel"), 403, "missing_scope")
    with keyed_server.client("a_submit") as c:
        # the scope is checked before the job is looked up: same 403 for any id
        for jid in (jobs["a"]["id"], jobs["b"]["id"], uuid.uuid4().hex):
            assert_error_shape(c.get(f"/api/v1/calibrations/{jid}"), 403, "missing_scope")
        assert_error_shape(c.get("/api/v1/calibrations"), 403, "missing_scope")


def test_other_station_job_looks_like_no_job(keyed_server: Server, jobs) -> None:
    a_id, missing = jobs["a"]["id"], uuid.uuid4().hex
    # Profiles are not a station's records: a station key is refused them with 403
    # missing_scope (tests/service/test_profiles.py), so they are not in this sweep.
    routes = [(m, p) for m, p in _routes(keyed_server)
              if "{" in p and m == "GET" and not p.startswith("/api/v1/profiles")]
    assert len(routes) >= 5
    with keyed_server.client("b") as b:
        for _, path in routes:
            theirs = b.get(_fill(path, a_id))
            nobody = b.get(_fill(path, missing))
            e1, e2 = assert_error_shape(theirs, 404, "not_found"), assert_error_shape(nobody, 404, "not_found")
            # identical apart from the id itself
            assert e1["message"].replace(a_id, "ID") == e2["message"].replace(missing, "ID"), path
            assert e1["detail"] == e2["detail"]
        assert_error_shape(b.post(f"/api/v1/calibrations/{a_id}/cancel"), 404, "not_found")
        listed = b.get("/api/v1/calibrations").json()["items"]
        assert {j["station"] for j in listed} == {"station-B"} and jobs["b"]["id"] in {j["id"] for j in listed}
        assert b.get("/api/v1/calibrations", params={"station": "station-A"}).json() == \
            {"items": [], "next_cursor": None}
    with keyed_server.client("a") as a:
        assert a.get(f"/api/v1/calibrations/{a_id}").status_code == 200
        assert a.get(f"/api/v1/calibrations/{a_id}/model/0").status_code == 200
        assert a.get(f"/reports/{a_id}").status_code == 200
        assert jobs["b"]["id"] not in {j["id"] for j in a.get("/api/v1/calibrations").json()["items"]}
    with keyed_server.client("admin") as adm:
        ids = {j["id"] for j in adm.get("/api/v1/calibrations", params={"limit": 500}).json()["items"]}
        assert {jobs["a"]["id"], jobs["b"]["id"]} <= ids
        assert adm.get(f"/api/v1/calibrations/{jobs['b']['id']}/model/0").status_code == 200


def test_job_belongs_to_the_key_station(keyed_server: Server, jobs, datasets) -> None:
    assert jobs["a"]["station"] == "station-A" and jobs["b"]["station"] == "station-B"
    with keyed_server.client("a") as c:
        r = submit(c, image_files(left_images(datasets, 3)), {"board": BOARD, "station": "station-B"})
        assert_error_shape(r, 403, "station_mismatch")
        r = submit(c, image_files(left_images(datasets, 3)), {"board": BOARD, "station": "station-A"})
        assert r.status_code == 202
        assert c.get(f"/api/v1/calibrations/{r.json()['id']}").json()["station"] == "station-A"
        c.post(f"/api/v1/calibrations/{r.json()['id']}/cancel")


def test_signed_report_link(keyed_server: Server, jobs) -> None:
    a_id, b_id = jobs["a"]["id"], jobs["b"]["id"]
    with keyed_server.client("a") as c:
        link = c.get(f"/api/v1/calibrations/{a_id}/report-link").json()
        assert_error_shape(c.get(f"/api/v1/calibrations/{b_id}/report-link"), 404, "not_found")
    assert link["url"] == keyed_server.url + link["path"]
    token = link["path"].split("token=")[1]
    r = httpx.get(link["url"], timeout=30)  # a browser: no key
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html") and "<html" in r.text.lower()
    # the token opens only its own job's report
    assert_error_shape(httpx.get(f"{keyed_server.url}/reports/{b_id}?token={token}", timeout=30), 401, "invalid_link")
    exp, sig = token.split(".")
    for forged in (f"{int(exp) + 3600}.{sig}", f"{exp}.{sig[:-2]}AA", "0.", "garbage"):
        assert_error_shape(httpx.get(f"{keyed_server.url}/reports/{a_id}?token={forged}", timeout=30),
                           401, "invalid_link")


def test_report_token_expiry() -> None:
    secret = b"k" * 32
    token, expires = sign_report_token(secret, "job1", 60, now=1000.0)
    assert expires == 1060
    assert verify_report_token(secret, "job1", token, now=1059.0)
    assert not verify_report_token(secret, "job1", token, now=1061.0)
    assert not verify_report_token(secret, "job2", token, now=1000.0)
    assert not verify_report_token(b"j" * 32, "job1", token, now=1000.0)


def test_revoked_key_stops_at_once(keyed_server: Server) -> None:
    token = create_key(keyed_server.data_dir, "read", "station-R")
    with httpx.Client(base_url=keyed_server.url, headers={"Authorization": f"Bearer {token}"}) as c:
        assert c.get("/api/v1/calibrations").status_code == 200
        out = calsvc("keys", "list", "--data-dir", str(keyed_server.data_dir), cwd=keyed_server.data_dir.parent)
        kid = [line.split()[0] for line in out.stdout.splitlines() if "station-R" in line][0]
        calsvc("keys", "revoke", kid, "--data-dir", str(keyed_server.data_dir), cwd=keyed_server.data_dir.parent)
        assert_error_shape(c.get("/api/v1/calibrations"), 401, "unauthorized")
        r = calsvc("keys", "revoke", kid, "--data-dir", str(keyed_server.data_dir), check=False,
                   cwd=keyed_server.data_dir.parent)
        assert r.returncode == 1 and "no active key" in r.stderr


def test_keys_cli_contract_and_storage(tmp_path) -> None:
    data = tmp_path / "d"
    out = calsvc("keys", "create", "--data-dir", str(data), "--station", "S", "--scope", "submit,read",
                 cwd=tmp_path).stdout
    token = out.strip().splitlines()[-1]
    assert re.fullmatch(r"[A-Za-z0-9_-]{43}", token)  # token_urlsafe(32): 256 bits, alone on the line
    listing = calsvc("keys", "list", "--data-dir", str(data), cwd=tmp_path).stdout
    assert token not in listing and "S" in listing
    import hashlib
    conn = connect_data_dir(data)
    try:
        if dialect(conn) == "sqlite":
            conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            raw = db_path(data).read_bytes()
        else:  # every stored value of the key table, as text
            raw = repr([tuple(r) for r in conn.execute("SELECT * FROM api_keys").fetchall()]).encode()
    finally:
        conn.close()
    assert token.encode() not in raw  # only the digest is stored
    assert hashlib.sha256(token.encode()).hexdigest().encode() in raw
    bad = calsvc("keys", "create", "--data-dir", str(data), "--station", "S", "--scope", "root",
                 check=False, cwd=tmp_path)
    assert bad.returncode == 2 and "unknown scope" in bad.stderr
    tokens = {calsvc("keys", "create", "--data-dir", str(data), "--station", "S", cwd=tmp_path)
              .stdout.strip().splitlines()[-1] for _ in range(3)}
    assert len(tokens) == 3 and token not in tokens


def test_auth_off_is_explicit(tmp_path) -> None:
    """CALSVC_AUTH=off (local demo / development only) serves without keys;
    the default, on, was exercised above."""
    from tests.hardening.conftest import start_server, stop_server

    srv = start_server(tmp_path / "data", workers=0, env_extra={"CALSVC_AUTH": "off"})
    try:
        r = httpx.get(srv.url + "/api/v1/calibrations", timeout=30)
        assert r.status_code == 200 and r.json() == {"items": [], "next_cursor": None}
    finally:
        assert stop_server(srv) == 0
    bad = calsvc("serve", "--data-dir", str(tmp_path / "d2"), "--workers", "0", cwd=tmp_path, check=False,
                 env={"CALSVC_AUTH": "maybe"}, timeout=60)
    assert bad.returncode != 0 and "auth" in bad.stderr

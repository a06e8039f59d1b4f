"""Stored files are verified when served, and low storage is refused up
front (docs/hardening.md): a model with one digit changed, a report with an
injected script, a truncated corners file or a missing blob answer 500
``blob_corrupt`` in the one shape and show in /healthz; an upload that
would leave less than CALSVC_MIN_FREE_BYTES free is a 507 and stores
nothing; /healthz counts only worker processes that are alive."""
from __future__ import annotations

import os
import time

import httpx
import pytest

from store.db import connect_data_dir, write_tx
from tests.hardening.conftest import (
    BOARD,
    Server,
    assert_error_shape,
    create_key,
    image_files,
    left_images,
    start_server,
    stop_server,
    submit,
    wait_done,
)


@pytest.fixture(scope="module")
def done_job(keyed_server: Server, datasets) -> dict:
    with keyed_server.client("a") as c:
        r = submit(c, image_files(left_images(datasets, 5)), {"board": BOARD, "subset": {"method": "none"}})
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"])
    assert job["status"] == "succeeded", job
    return job


def _blob(server: Server, job_id: str, column: str) -> os.PathLike:
    conn = connect_data_dir(server.data_dir)
    try:
        if column == "model":
            (sha,) = conn.execute("SELECT sha256 FROM result_models WHERE job_id = ? AND camera = 0",
                                  (job_id,)).fetchone()
        else:
            (sha,) = conn.execute(f"SELECT {column}_sha256 FROM results WHERE job_id = ?", (job_id,)).fetchone()
    finally:
        conn.close()
    return server.data_dir / "blobs" / sha[:2] / sha[2:]


def _damage(path, how: str) -> bytes:
    data = open(path, "rb").read()
    if how == "digit":
        i = next(i for i, b in enumerate(data) if chr(b).isdigit())
        bad = data[:i] + (b"7" if data[i:i + 1] != b"7" else b"3") + data[i + 1:]
    elif how == "script":
        bad = data.replace(b"</body>", b"<script>alert(1)</script></body>")
    elif how == "truncate":
        bad = data[: len(data) // 2]
    elif how == "utf8":
        bad = data + b"\xff\xfe"
    else:
        bad = b""
    with open(path, "wb") as f:
        f.write(bad)
    if how == "missing":
        os.unlink(path)
    return data


CASES = [("model", "digit", "/api/v1/calibrations/{id}/model/0"),
         ("report", "script", "/reports/{id}"),
         ("corners", "truncate", "/api/v1/calibrations/{id}/corners"),
         ("model", "utf8", "/api/v1/calibrations/{id}/model/0"),
         ("report", "missing", "/reports/{id}")]


@pytest.mark.parametrize("column,how,route", CASES, ids=[f"{c}-{h}" for c, h, _ in CASES])
def test_damaged_blob_is_500_blob_corrupt(keyed_server: Server, done_job: dict, column: str, how: str,
                                          route: str) -> None:
    url = route.format(id=done_job["id"])
    with keyed_server.client("a") as c:
        # verified once while intact (and a report exists as a blob only after its first GET)
        assert c.get(url).status_code == 200
        path = _blob(keyed_server, done_job["id"], column)
        good = _damage(path, how)
        try:
            err = assert_error_shape(c.get(url), 500, "blob_corrupt")
            assert err["detail"]["reason"], err
            health = httpx.get(f"{keyed_server.url}/healthz").json()
            assert health["status"] == "degraded" and any("damaged blob" in p for p in health["problems"]), health
        finally:
            with open(path, "wb") as f:
                f.write(good)
        assert c.get(url).status_code == 200
    assert httpx.get(f"{keyed_server.url}/healthz").json()["status"] == "ok"


def test_low_storage_is_507_and_stores_nothing(tmp_path, datasets) -> None:
    data = tmp_path / "data"
    srv = start_server(data, workers=1, keys={"admin": create_key(data, "admin")},
                       env_extra={"CALSVC_MIN_FREE_BYTES": str(10**18)})  # more than any disk has free
    try:
        with srv.client() as c:
            err = assert_error_shape(submit(c, image_files(left_images(datasets, 3))), 507, "insufficient_storage")
            assert err["detail"]["free_bytes"] < err["detail"]["needed_bytes"]
            assert c.get("/api/v1/calibrations").json()["items"] == []
        health = httpx.get(f"{srv.url}/healthz").json()
        assert health["status"] == "degraded" and any("low storage" in p for p in health["problems"]), health
        assert not any((data / "tmp" / "uploads").glob("*/*"))
        # a worker process that is gone is not counted, whatever its row says
        assert health["workers"] == 1
        conn = connect_data_dir(data)
        with write_tx(conn):
            conn.execute("INSERT INTO workers (id, pid, host, started_at, heartbeat_at) VALUES (?, ?, ?, ?, ?)",
                         ("ghost", 2**22 + 12345, os.uname().nodename, time.time(), time.time()))
        conn.close()
        assert httpx.get(f"{srv.url}/healthz").json()["workers"] == 1
    finally:
        assert stop_server(srv) == 0


def test_report_security_headers(keyed_server: Server, done_job: dict) -> None:
    with keyed_server.client("a") as c:
        r = c.get(f"/reports/{done_job['id']}")
        api = c.get(f"/api/v1/calibrations/{done_job['id']}")
    assert r.status_code == 200
    csp = r.headers["content-security-policy"]
    assert "default-src 'none'" in csp and "script-src" not in csp and "frame-ancestors 'none'" in csp
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["cache-control"] == "private, no-store"
    assert api.headers["x-content-type-options"] == "nosniff"

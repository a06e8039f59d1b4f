"""A PostgreSQL outage under a real API server and a real procrastinate
worker (docs/postgresql.md): the test's own database refuses connections
for a few seconds and every connection to it is terminated, then it comes
back. The worker process does not exit, reconnects, and a job running
during the outage and one submitted after it each succeed exactly once
(one result set, no job left running, procrastinate's jobs finished); the
API server answers again. PostgreSQL only: SQLite has no server to lose."""
from __future__ import annotations

import os
import secrets
import signal
import subprocess
import time
from pathlib import Path

import httpx
import psycopg
import pytest

from service import serve_process
from tests.conftest import pg_admin_connect, pg_url
from tests.support.http import image_files, left_images, submit, wait_done
from tests.support.polling import wait_until
from tests.support.servers import CALSVC, SERVICE_ENV, calsvc

OUTAGE_S = 6.0
SLOW = {"board": "chessboard:8x6:0.025", "subset": {"method": "none"}}


@pytest.fixture
def outage_db(store_backend: str):
    """A database of this test only (the outage must touch nothing else); its URL."""
    if store_backend != "postgresql":
        pytest.skip("a database-server outage: PostgreSQL only")
    name = f"calsvc_outage_{os.getpid()}_{secrets.token_hex(3)}"
    with pg_admin_connect() as c:
        c.execute(f"CREATE DATABASE {name}")
    yield name
    with pg_admin_connect() as c:
        c.execute(f"ALTER DATABASE {name} ALLOW_CONNECTIONS true")
        c.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


def _backends(name: str) -> int:
    with pg_admin_connect() as c:
        return c.execute("SELECT count(*) FROM pg_stat_activity WHERE datname = %s", (name,)).fetchone()[0]


def _cut(name: str) -> int:
    """Refuse new connections to ``name`` and end every open one, waiting
    for each to be gone (a terminated backend exits asynchronously, and one
    that was starting up as the ALTER committed shows up a moment later: a
    second sweep ends it); how many were ended."""
    ended = 0
    with pg_admin_connect() as c:
        c.execute(f"ALTER DATABASE {name} ALLOW_CONNECTIONS false")
        for _ in range(3):
            n = sum(1 for r in c.execute("SELECT pg_terminate_backend(pid, 5000) FROM pg_stat_activity"
                                         " WHERE datname = %s AND pid <> pg_backend_pid()", (name,)) if r[0])
            ended += n
            if not n:
                break
            time.sleep(0.05)
    return ended


def _restore(name: str) -> None:
    with pg_admin_connect() as c:
        c.execute(f"ALTER DATABASE {name} ALLOW_CONNECTIONS true")


def _get(c: httpx.Client, path: str) -> dict | None:
    try:
        r = c.get(path)
    except httpx.HTTPError:
        return None
    return r.json() if r.status_code == 200 else None


def test_worker_and_api_survive_a_database_outage(tmp_path: Path, datasets: Path, outage_db: str) -> None:
    url = pg_url(outage_db)
    env = {**os.environ, **SERVICE_ENV, "CALSVC_DATABASE_URL": url, "CALSVC_DETECT_THREADS": "1"}
    data = tmp_path / "data"
    data.mkdir()
    calsvc("migrate", "--data-dir", str(data), cwd=tmp_path, env=env)
    token = calsvc("keys", "create", "--data-dir", str(data), "--scope", "admin", cwd=tmp_path,
                   env=env).stdout.strip().splitlines()[-1]
    api_log, worker_log = tmp_path / "api.log", tmp_path / "worker.log"
    api = serve_process.start_serve(data, workers=0, env=env, log=api_log, cwd=tmp_path)
    with open(worker_log, "ab") as out:
        worker = subprocess.Popen([str(CALSVC), "worker", "--data-dir", str(data)], stdout=out,
                                  stderr=subprocess.STDOUT, env=env, cwd=tmp_path)
    try:
        with httpx.Client(base_url=api.url, timeout=60, headers={"Authorization": f"Bearer {token}"}) as c:
            # job A: 30 wide-angle 1280x960 views on one detection thread (>= 1 s of detection with detector
            # v5, then the solve), running when the database goes
            wide = sorted((datasets / "udacity_gopro_wide_8x6").glob("GOPR*.jpg"))[:30]
            r = submit(c, image_files(wide), SLOW)
            assert r.status_code == 202, r.text
            a = r.json()["id"]
            wait_until(lambda: (j := _get(c, f"/api/v1/calibrations/{a}")) and j["status"] == "running"
                       and (j.get("progress") or {}).get("stage") == "detect", 120, "job A running", every=0.1)
            ended = _cut(outage_db)
            assert ended >= 2, f"only {ended} connections ended (API and worker both hold some)"
            t_cut = time.monotonic()
            while time.monotonic() - t_cut < OUTAGE_S:
                assert _backends(outage_db) == 0, "a connection got through while the database refused them"
                assert worker.poll() is None, worker_log.read_text()[-3000:]
                time.sleep(0.5)
            # the API does not pretend: no 200 while the database is away
            try:
                r = c.get(f"/api/v1/calibrations/{a}")
                assert r.status_code >= 500, r.text
            except httpx.HTTPError:
                pass
            _restore(outage_db)
            # job B, submitted after the outage, on the same API server (it answers again)
            r = wait_until(lambda: (x := _try_submit(c, left_images(datasets, 6))) is not None and x, 60,
                           "the API accepting a job after the outage", every=0.1)
            b = r.json()["id"]
            jobs = {j: wait_done(c, j, timeout=300) for j in (a, b)}
            for j, job in jobs.items():
                assert job["status"] == "succeeded", (j, job, worker_log.read_text()[-4000:])
            assert worker.poll() is None, "the worker exited"
        log = worker_log.read_text()
        # it did see the outage (the test is not passing by missing it)
        assert any(m in log for m in ("database error (", "heartbeat failed", "watchdog check failed",
                                      "database unreachable", "maintenance failed")), log[-3000:]
        with psycopg.connect(url, autocommit=True) as conn:
            for j in (a, b):
                assert conn.execute("SELECT count(*) FROM results WHERE job_id = %s", (j,)).fetchone()[0] == 1
            assert conn.execute("SELECT count(*) FROM jobs WHERE status IN ('queued', 'running')").fetchone()[0] == 0
            # procrastinate's side: nothing left to do or doing for these jobs (finished ones are deleted)
            left = conn.execute("SELECT status, args FROM procrastinate_jobs WHERE status IN ('todo', 'doing')"
                                ).fetchall()
            assert not left, left
            rows = conn.execute("SELECT id, attempts FROM jobs WHERE id IN (%s, %s)", (a, b)).fetchall()
            assert all(1 <= att <= 2 for _, att in rows), rows  # A may have been claimed again after the outage
    finally:
        if worker.poll() is None:
            worker.send_signal(signal.SIGTERM)
            try:
                worker.wait(30)
            except subprocess.TimeoutExpired:
                worker.kill()
                worker.wait()
        serve_process.stop_process(api.proc, 30.0)


def _try_submit(c: httpx.Client, paths: list[Path]) -> httpx.Response | None:
    try:
        r = submit(c, image_files(paths))
    except httpx.HTTPError:
        return None
    return r if r.status_code == 202 else None

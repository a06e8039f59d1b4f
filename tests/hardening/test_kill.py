"""Crash test with real processes (docs/hardening.md), on the run's store backend
(--db): 50 small jobs (4 real images each) submitted round-robin to 2 API
servers on one data dir / database into 3 `calsvc worker` processes while the test
SIGKILLs a worker holding a job at 8 points of the submission (seeded choice
of the worker; the kill waits until some worker holds a job, so all 8 land
mid-job however fast the jobs are) and restarts it, as the supervisor would,
and SIGKILLs the API server once in the middle of an upload.

Afterwards: every job is in exactly one terminal state (all succeeded), none
lost, none with two result sets, every input blob intact, PRAGMA
integrity_check ok, and the upload cut by the server kill never became a
job (its retry with the same Idempotency-Key made exactly one).

Then graceful shutdown: SIGTERM to every worker mid-job gives the running
jobs back (attempt not counted), and workers started again finish them.
"""
from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import httpx
import pytest

from store.db import Conn, connect_data_dir, dialect
from tests.hardening.conftest import (
    BASE_ENV,
    BOARD,
    CALSVC,
    TERMINAL,
    create_key,
    image_files,
    left_images,
    start_server,
    stop_server,
)

N_JOBS = 50
N_WORKERS = 3
LEASE_S = 2.0
SEED = 8
MAX_KILLS = 8
# after submitting these jobs the test SIGKILLs a busy worker: a timer-driven killer missed kills once
# the jobs got fast (50 jobs done in ~15 s with detector v4)
KILL_AFTER_JOB = (3, 9, 15, 21, 28, 34, 40, 45)
KILL_WAIT_S = 60.0  # a replacement worker needs ~5 s to start on a loaded 2-core machine
WORKER_ENV = {**BASE_ENV, "CALSVC_LEASE_SECONDS": str(LEASE_S), "CALSVC_POLL_SECONDS": "0.1"}


class Workers:
    """N `calsvc worker` processes; killed ones are replaced."""

    def __init__(self, data_dir: Path, n: int, log_dir: Path) -> None:
        self.data_dir, self.log_dir = data_dir, log_dir
        self.procs = [self._spawn(i) for i in range(n)]
        self.kills = 0

    def _spawn(self, i: int) -> subprocess.Popen:
        with open(self.log_dir / f"worker-{i}.log", "ab") as out:
            return subprocess.Popen([str(CALSVC), "worker", "--data-dir", str(self.data_dir)], stdout=out,
                                    stderr=subprocess.STDOUT, env={**os.environ, **WORKER_ENV},
                                    cwd=self.log_dir)

    def holders(self) -> set[int]:
        """pids of workers holding a running job now."""
        conn = connect_data_dir(self.data_dir)
        try:
            rows = conn.execute("SELECT worker_id FROM jobs WHERE status = 'running'").fetchall()
        finally:
            conn.close()
        return {int(r[0].split(":")[1]) for r in rows if r[0]}

    def kill_one(self, rng: random.Random) -> bool:
        """SIGKILL a random worker that holds a running job (so the kill lands
        mid-job, not during its start-up) and start a replacement. False when
        no worker holds a job right now."""
        holders = self.holders()
        busy = [i for i, p in enumerate(self.procs) if p.poll() is None and p.pid in holders]
        if not busy:
            return False
        pick = rng.choice(busy)
        p = self.procs[pick]
        p.send_signal(signal.SIGKILL)
        assert p.wait(timeout=10) == -signal.SIGKILL
        self.kills += 1
        self.procs[pick] = self._spawn(pick)
        return True

    def terminate_all(self) -> list[int]:
        for p in self.procs:
            p.send_signal(signal.SIGTERM)
        return [p.wait(timeout=30) for p in self.procs]

    def kill_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def _job_files(datasets: Path, k: int, n: int = 4) -> list:
    """n consecutive images of the 9x6 left set starting at k (cyclic)."""
    paths = left_images(datasets)
    return image_files([paths[(k + j) % len(paths)] for j in range(n)])


def _config(seed: int) -> str:
    return json.dumps({"board": BOARD, "lensmodel": "LENSMODEL_OPENCV4", "seed": seed})


def _multipart(files: list, seed: int) -> tuple[dict[str, str], bytes]:
    req = httpx.Request("POST", "http://x/api/v1/calibrations", data={"config": _config(seed)}, files=files)
    return dict(req.headers), req.read()


def _cut_upload(server_url: str, token: str, idem_key: str, headers: dict[str, str], body: bytes,
                upload_tmp: Path, server_proc: subprocess.Popen) -> None:
    """Send the request head and half of the body over a raw socket, wait
    until the server streams the upload to disk, then SIGKILL the server."""
    u = urlparse(server_url)
    before = set(upload_tmp.iterdir()) if upload_tmp.is_dir() else set()
    sock = socket.create_connection((u.hostname, u.port))
    try:
        head = ["POST /api/v1/calibrations HTTP/1.1", f"Host: {u.netloc}", f"Authorization: Bearer {token}",
                f"Content-Type: {headers['content-type']}", f"Content-Length: {len(body)}",
                f"Idempotency-Key: {idem_key}"]
        sock.sendall(("\r\n".join(head) + "\r\n\r\n").encode())
        sock.sendall(body[: len(body) // 2])
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            new = set(upload_tmp.iterdir()) - before if upload_tmp.is_dir() else set()
            if any(any(d.iterdir()) for d in new):
                break
            time.sleep(0.02)
        else:
            raise AssertionError("the server never started writing the upload")
        server_proc.send_signal(signal.SIGKILL)
        assert server_proc.wait(timeout=10) == -signal.SIGKILL
    finally:
        sock.close()


def _post(url: str, token: str, files: list, key: str, seed: int, attempts: int = 5) -> str:
    for i in range(attempts):
        try:
            r = httpx.post(f"{url}/api/v1/calibrations", headers={"Authorization": f"Bearer {token}",
                                                                   "Idempotency-Key": key},
                           data={"config": _config(seed)}, files=files, timeout=60)
            assert r.status_code in (200, 202), r.text
            return r.json()["id"]
        except httpx.TransportError:
            time.sleep(0.5 * (i + 1))
    raise AssertionError(f"submission {key} failed {attempts} times")


def _db(data: Path) -> Conn:
    conn = connect_data_dir(data)
    return conn


def _wait_all_terminal(data: Path, ids: list[str], timeout: float, on_tick=None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        conn = _db(data)
        try:
            q = ",".join("?" * len(ids))
            left = conn.execute(f"SELECT COUNT(*) FROM jobs WHERE id IN ({q}) AND status NOT IN "
                                "('succeeded', 'failed', 'cancelled')", ids).fetchone()[0]
        finally:
            conn.close()
        if left == 0:
            return
        if on_tick is not None:
            on_tick()
        time.sleep(0.2)
    raise AssertionError(f"{left} job(s) not terminal after {timeout} s")


def _check_store(data: Path, expected_ids: set[str]) -> list[Any]:
    conn = _db(data)
    try:
        assert dialect(conn) == "postgresql" or conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        jobs = conn.execute("SELECT * FROM jobs").fetchall()
        assert {j["id"] for j in jobs} == expected_ids  # none lost, no extra (partial) job
        for j in jobs:
            assert j["status"] in TERMINAL
            n_res = conn.execute("SELECT COUNT(*) FROM results WHERE job_id = ?", (j["id"],)).fetchone()[0]
            n_mod = conn.execute("SELECT COUNT(*) FROM result_models WHERE job_id = ?", (j["id"],)).fetchone()[0]
            if j["status"] == "succeeded":
                assert (n_res, n_mod) == (1, 1), j["id"]
                res = conn.execute("SELECT attempt FROM results WHERE job_id = ?", (j["id"],)).fetchone()
                assert res["attempt"] == j["attempts"]  # written by the claim that finished
            else:
                assert (n_res, n_mod) == (0, 0), j["id"]
            inputs = conn.execute("SELECT sha256, size_bytes FROM job_inputs WHERE job_id = ?", (j["id"],)).fetchall()
            assert len(inputs) >= 4
            for inp in inputs:
                blob = data / "blobs" / inp["sha256"][:2] / inp["sha256"][2:]
                raw = blob.read_bytes()
                assert len(raw) == inp["size_bytes"] and hashlib.sha256(raw).hexdigest() == inp["sha256"]
        return jobs
    finally:
        conn.close()


@pytest.mark.slow
@pytest.mark.timeout(480)
def test_kill_workers_and_server_lose_nothing(tmp_path: Path, datasets: Path) -> None:
    data = tmp_path / "data"
    token = create_key(data, "submit,read", "kill-station")
    srv_env = {"CALSVC_MAX_ATTEMPTS": "25"}  # random kills may hit a job several times
    servers = [start_server(data, workers=0, env_extra=srv_env) for _ in range(2)]
    workers = Workers(data, N_WORKERS, tmp_path)
    rng = random.Random(SEED)
    ids: dict[str, str] = {}

    def unfinished() -> int:
        conn = _db(data)
        try:
            return conn.execute("SELECT COUNT(*) FROM jobs WHERE status IN ('queued', 'running')").fetchone()[0]
        finally:
            conn.close()

    def kill_a_busy_worker() -> bool:
        """SIGKILL a worker holding a job, waiting for one while jobs are left;
        False when every job finished first (the kill moves to the next job)."""
        deadline = time.monotonic() + KILL_WAIT_S
        while not workers.kill_one(rng):
            if not unfinished():
                return False
            if time.monotonic() > deadline:
                raise AssertionError(f"no worker held a job for {KILL_WAIT_S} s (kill {workers.kills + 1})")
            time.sleep(0.02)
        return True

    t0 = time.monotonic()
    pending_kills = 0
    try:
        for k in range(N_JOBS):
            srv = servers[k % 2]
            if k == N_JOBS // 2:
                # an API server dies mid-upload; nothing of that upload may become a job
                headers, body = _multipart(_job_files(datasets, k), k)
                _cut_upload(srv.url, token, f"job-{k}", headers, body, data / "tmp" / "uploads", srv.proc)
                conn = _db(data)
                n_before = conn.execute("SELECT COUNT(*) FROM jobs").fetchone()[0]
                conn.close()
                assert n_before == k
                srv = servers[k % 2] = start_server(data, workers=0, env_extra=srv_env)
            ids[f"job-{k}"] = _post(srv.url, token, _job_files(datasets, k), f"job-{k}", k)
            pending_kills += k in KILL_AFTER_JOB
            if pending_kills and kill_a_busy_worker():
                pending_kills -= 1
        _wait_all_terminal(data, list(ids.values()), 360)  # PostgreSQL: 10 s stalled wait per kill
    except BaseException:
        for s in servers:
            s.proc.kill()
        raise
    finally:
        workers.kill_all()
    elapsed = time.monotonic() - t0
    assert workers.kills == MAX_KILLS == len(KILL_AFTER_JOB), workers.kills  # the acceptance's 8 worker SIGKILLs, all mid-job
    jobs = _check_store(data, set(ids.values()))
    assert [j["status"] for j in jobs].count("succeeded") == N_JOBS, [(j["id"], j["error_code"]) for j in jobs]
    assert sum(j["attempts"] for j in jobs) > N_JOBS  # some jobs really were interrupted and redone
    # the same request retried with the same key after the crash is the same job, not a
    # second one, whichever API server it reaches
    for s in servers:
        assert _post(s.url, token, _job_files(datasets, 3), "job-3", 3) == ids["job-3"]
    srv = servers[0]
    # results are right: fx of every job within 3 % of the median, reprojection RMS < 1 px
    with httpx.Client(base_url=srv.url, headers={"Authorization": f"Bearer {token}"}, timeout=60) as c:
        cams = [c.get(f"/api/v1/calibrations/{jid}").json()["result"]["cameras"][0] for jid in ids.values()]
    fx = sorted(cam["intrinsics"][0] for cam in cams)
    med = fx[len(fx) // 2]
    assert all(abs(f / med - 1) < 0.03 for f in fx), (fx[0], med, fx[-1])
    assert all(cam["rms_px"] < 1.0 for cam in cams)
    print(f"\nkill test: {N_JOBS} jobs in {elapsed:.0f} s, {workers.kills} worker SIGKILLs "
          f"(all mid-job), {sum(j['attempts'] for j in jobs)} claims, 1 server SIGKILL, 2 API servers")
    assert [stop_server(s) for s in servers] == [0, 0]


@pytest.mark.slow
def test_sigterm_gives_running_jobs_back_and_restart_finishes(tmp_path: Path, datasets: Path) -> None:
    data = tmp_path / "data"
    token = create_key(data, "submit,read", "term-station")
    srv = start_server(data, workers=0)
    ids = [_post(srv.url, token, _job_files(datasets, k, 10), f"t{k}", k) for k in range(4)]
    workers = Workers(data, 2, tmp_path)
    try:
        deadline = time.monotonic() + 60
        while len(workers.holders()) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        held = workers.holders()
        assert len(held) == 2, "two jobs never ran at once"
        t0 = time.monotonic()
        assert workers.terminate_all() == [0, 0]
        assert time.monotonic() - t0 < 15
        conn = _db(data)
        rows = conn.execute("SELECT status, attempts, worker_id FROM jobs").fetchall()
        conn.close()
        assert all(r["status"] in ("queued", "succeeded") for r in rows), [dict(r) for r in rows]
        assert all(r["worker_id"] is None for r in rows if r["status"] == "queued")
        assert sum(r["status"] == "queued" for r in rows) >= 2  # the interrupted ones are back in the queue
        assert all(r["attempts"] == 0 for r in rows if r["status"] == "queued")
        workers = Workers(data, 2, tmp_path)
        _wait_all_terminal(data, ids, 180)
    finally:
        workers.kill_all()
        stop_server(srv)
    conn = _db(data)
    try:
        for jid in ids:
            status, attempts = conn.execute("SELECT status, attempts FROM jobs WHERE id = ?", (jid,)).fetchone()
            assert status == "succeeded"
            assert conn.execute("SELECT COUNT(*) FROM results WHERE job_id = ?", (jid,)).fetchone()[0] == 1
    finally:
        conn.close()

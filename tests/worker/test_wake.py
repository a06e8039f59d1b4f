"""`calsvc serve` wakes its idle workers when it accepts a job (SIGUSR2,
docs: worker/loop.py): with a 30 s idle wait the job still starts within a
second of its 202; a worker that gets the wake signal at any time (idle,
mid-job, many at once) keeps running and finishes its jobs."""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from store import open_data_dir
from store.db import connect_data_dir
from tests.support.http import image_files, left_images, submit, wait_done
from tests.support.polling import wait_until
from tests.support.servers import start_server, stop_server
from tests.support.store_jobs import job_row, make_image_job
from tests.worker.test_kill import CALSVC
from worker.options import WAKE_SIGNAL

IDLE_S = 30.0  # far longer than any wait below: a claim within it is the wake's doing


def _claimed_at(data: Path, jid: str) -> float:
    conn = connect_data_dir(data)
    try:
        return conn.execute("SELECT MIN(at) FROM job_progress WHERE job_id = ?", (jid,)).fetchone()[0]
    finally:
        conn.close()


def _registered(data: Path) -> int:
    conn, _ = open_data_dir(data, apply_migrations=False)
    try:
        return conn.execute("SELECT COUNT(*) FROM workers WHERE stopped_at IS NULL").fetchone()[0]
    finally:
        conn.close()


def test_serve_wakes_its_idle_worker_on_submit(tmp_path: Path, datasets: Path) -> None:
    data = tmp_path / "data"
    srv = start_server(data, workers=1, env_extra={"CALSVC_POLL_SECONDS": str(IDLE_S)})
    try:
        wait_until(lambda: _registered(data) == 1, 60, "the worker registered")
        time.sleep(1.0)  # its first claim found nothing: it is in its 30 s idle wait now
        with srv.client() as c:
            t0 = time.time()
            r = submit(c, image_files(left_images(datasets, 4)))
            assert r.status_code == 202, r.text
            job = wait_done(c, r.json()["id"], timeout=IDLE_S - 5)
        assert job["status"] == "succeeded", job["error"]
        started = _claimed_at(data, job["id"]) - t0
        print(f"\n202 -> first progress row {started:.3f} s (idle wait {IDLE_S:.0f} s)")
        assert started < 3.0  # measured ~0.05 s; without the wake the claim waits up to 30 s
    finally:
        assert stop_server(srv) == 0


def test_wake_signals_at_any_time_do_no_harm(tmp_path: Path, datasets: Path) -> None:
    data = tmp_path / "data"
    first = make_image_job(data, datasets, 30, slow=True)  # seconds of work: the signals land mid-job
    env = {**os.environ, "CALSVC_LEASE_SECONDS": "5", "CALSVC_POLL_SECONDS": str(IDLE_S),
           "CALSVC_DETECT_THREADS": "1"}
    with open(tmp_path / "w.log", "ab") as out:
        p = subprocess.Popen([str(CALSVC), "worker", "--data-dir", str(data)], stdout=out,
                             stderr=subprocess.STDOUT, env=env, cwd=tmp_path)
    try:
        wait_until(lambda: job_row(data, first).status == "running", 60, "the first job running")
        for _ in range(20):
            os.kill(p.pid, WAKE_SIGNAL)
            time.sleep(0.01)
        job = wait_until(lambda: (j := job_row(data, first)).terminal and j, 120, "the first job to finish")
        assert job.status == "succeeded", (job.error_code, job.error_message)
        # idle now (a 30 s wait); a second job, then one wake: it is claimed at once
        second = make_image_job(data, datasets, 4)
        time.sleep(0.5)
        t0 = time.monotonic()
        os.kill(p.pid, WAKE_SIGNAL)
        job = wait_until(lambda: (j := job_row(data, second)).terminal and j, IDLE_S - 5, "the second job")
        assert job.status == "succeeded" and time.monotonic() - t0 < IDLE_S - 5
        assert p.poll() is None  # still running after 21 wake signals
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)  # and a stop while idle ends the wait at once
        assert p.wait(timeout=20) == 0
        assert time.monotonic() - t0 < 5
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()

"""Real worker processes (`calsvc worker`) on a real SQLite file: a worker
SIGKILLed mid-job loses its lease and the job still completes exactly once;
SIGTERM gives the job back; the supervisor restarts dead workers."""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from store import open_data_dir
from store.db import dialect
from store.jobs import progress_history
from store.results import count_results, get_result
from tests.support.polling import wait_until
from tests.support.store_jobs import job_row, make_image_job
from worker.options import WorkerOptions
from worker.supervisor import Supervisor

REPO = Path(__file__).resolve().parents[2]
CALSVC = REPO / ".venv" / "bin" / "calsvc"
LEASE_S = 2.0


def _worker(data_dir: Path, log: Path) -> subprocess.Popen:
    env = {**os.environ, "CALSVC_LEASE_SECONDS": str(LEASE_S), "CALSVC_POLL_SECONDS": "0.1",
           "CALSVC_DETECT_THREADS": "1"}
    with open(log, "ab") as out:
        return subprocess.Popen([str(CALSVC), "worker", "--data-dir", str(data_dir)], stdout=out,
                                stderr=subprocess.STDOUT, env=env, cwd=log.parent)


def _holder_pid(data_dir: Path, jid: str) -> int | None:
    """pid of the worker currently running ``jid`` mid-detection (the progress
    row of the detect stage written: its first write, or a later one; rows
    are throttled to one per 0.5 s within a stage)."""
    job = job_row(data_dir, jid)
    if job.status == "running" and job.progress_stage == "detect":
        return int(job.worker_id.split(":")[1])
    return None


def test_sigkill_mid_job_completes_exactly_once(tmp_path: Path, datasets: Path) -> None:
    data = tmp_path / "data"
    # 30 1280x960 images (detection >= 1 s on one thread): 8 of the 640x480 ones were detected within
    # one poll with detector v4, 12 of these within the progress throttle with v5 (both seen on CI)
    jid = make_image_job(data, datasets, 30, slow=True)
    procs = [_worker(data, tmp_path / f"w{i}.log") for i in range(2)]
    try:
        victim = wait_until(lambda: _holder_pid(data, jid), 60, "the job to be mid-detection")
        by_pid = {p.pid: p for p in procs}
        assert victim in by_pid
        os.kill(victim, signal.SIGKILL)
        assert by_pid[victim].wait(timeout=10) == -signal.SIGKILL
        job = wait_until(lambda: (j := job_row(data, jid)).terminal and j, 120, "the job to finish")
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            p.wait(timeout=30)
    assert job.status == "succeeded", (job.error_code, job.error_message)
    assert job.attempts == 2  # the killed claim and the one that finished
    conn, _ = open_data_dir(data)
    try:
        assert count_results(conn, jid) == 1
        assert get_result(conn, jid).attempt == 2
        attempts = {p["attempt"] for p in progress_history(conn, jid)}
        assert attempts == {1, 2}  # progress rows from both runs, the first cut short
        assert conn.execute("SELECT COUNT(*) FROM result_models WHERE job_id = ?", (jid,)).fetchone()[0] == 1
        assert dialect(conn) == "postgresql" or conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        conn.close()


def test_sigterm_requeues_running_job(tmp_path: Path, datasets: Path) -> None:
    data = tmp_path / "data"
    # a job that runs for many seconds after its first detection (a small 640x480 job can end
    # before the signal is handled on an idle machine: seen on CI)
    jid = make_image_job(data, datasets, 30, slow=True)
    p = _worker(data, tmp_path / "w.log")
    try:
        wait_until(lambda: _holder_pid(data, jid), 60, "the job to be running")
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=20) == 0
        stop_s = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    job = job_row(data, jid)
    assert job.status == "queued" and job.attempts == 0 and job.worker_id is None
    assert stop_s < 10


def test_supervisor_restarts_dead_worker(tmp_path: Path) -> None:
    data = tmp_path / "data"
    open_data_dir(data)[0].close()
    sup = Supervisor(2, WorkerOptions(data_dir=data, lease_seconds=LEASE_S, poll_seconds=0.1),
                     check_seconds=0.1, grace_seconds=10)
    sup.start()
    try:
        first = wait_until(lambda: len(sup.pids()) == 2 and sup.pids(), 10, "two workers")
        os.kill(first[0], signal.SIGKILL)
        now = wait_until(lambda: (p := sup.pids()) and len(p) == 2 and first[0] not in p and p, 15, "a restart")
        assert first[1] in now and sup.restarts == 1
    finally:
        sup.stop()
    assert sup.pids() == []


def test_timeout_gives_a_lone_calsvc_worker_a_fresh_process(tmp_path: Path, datasets: Path) -> None:
    """A job past its ``max_run_seconds`` fails with ``timeout`` and the
    `calsvc worker` that ran it does not go on in the same process image:
    on SQLite it exits 75 (its service manager starts it again); the
    procrastinate worker, with no supervisor above it, re-executes itself
    (same pid, a new process image) and runs the next job."""
    data = tmp_path / "data"
    long = make_image_job(data, datasets, 13, subset={"method": "exhaustive", "n_min": 3}, max_run_seconds=1)
    log = tmp_path / "w.log"
    p = _worker(data, log)
    try:
        job = wait_until(lambda: (j := job_row(data, long)).terminal and j, 120, "the long job to time out")
        assert job.status == "failed" and job.error_code == "timeout", (job.error_code, job.error_message)
        conn, _ = open_data_dir(data, apply_migrations=False)
        try:
            pg = dialect(conn) == "postgresql"
        finally:
            conn.close()
        if not pg:
            assert p.wait(timeout=30) == 75, log.read_text()[-3000:]
            return
        wait_until(lambda: log.read_text().count("Starting worker on queues") >= 2, 60, "the worker to re-execute")
        assert p.poll() is None, log.read_text()[-3000:]
        nxt = make_image_job(data, datasets, 5)
        job = wait_until(lambda: (j := job_row(data, nxt)).terminal and j, 120, "the next job")
        assert job.status == "succeeded", (job.error_code, job.error_message)
        assert job_row(data, long).attempts == 1  # the timed-out job was not run again after the restart
    finally:
        if p.poll() is None:
            p.terminate()
            p.wait(timeout=30)

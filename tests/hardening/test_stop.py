"""Cancel and run-time limits stop the work itself, not only the job's
status (docs/hardening.md): a job cancelled during an exhaustive subset
search stops using CPU within 2 s (the worker's and its pool children's CPU
time from /proc), and a job past ``max_run_seconds`` fails with ``timeout``,
its worker process is replaced, and the next job runs."""
from __future__ import annotations

import os
import time

import pytest

from store.db import connect_data_dir
from tests.hardening.conftest import (
    BOARD,
    Server,
    create_key,
    image_files,
    left_images,
    start_server,
    stop_server,
    submit,
    wait_done,
)

# 13 views, every subset of 3..13 of them solved exactly: minutes of CPU
LONG_SEARCH = {"board": BOARD, "subset": {"method": "exhaustive", "n_min": 3}}


def _ticks(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def _tree_cpu_seconds(root: int) -> float:
    """CPU seconds of ``root`` and every live descendant."""
    parents: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    parents[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                pass
    tree, frontier = {root}, [root]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parents.items() if pp == p and c not in tree]
        tree.update(kids)
        frontier += kids
    total = 0
    for p in tree:
        try:
            total += _ticks(p)
        except OSError:
            pass
    return total / os.sysconf("SC_CLK_TCK")


def _live_worker_pids(server: Server) -> list[int]:
    conn = connect_data_dir(server.data_dir)
    try:
        pids = [r[0] for r in conn.execute("SELECT pid FROM workers WHERE stopped_at IS NULL")]
    finally:
        conn.close()
    return [p for p in pids if os.path.exists(f"/proc/{p}")]


def _wait_stage(client, job_id: str, stage: str, timeout: float = 180) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/calibrations/{job_id}").json()
        if job["status"] == "running" and (job.get("progress") or {}).get("stage") == stage:
            return job
        assert job["status"] in ("queued", "running"), job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} never reached stage {stage}")


@pytest.fixture(scope="module")
def stop_server_(tmp_path_factory) -> Server:
    data = tmp_path_factory.mktemp("stop") / "data"
    srv = start_server(data, workers=1, keys={"admin": create_key(data, "admin")},
                       env_extra={"CALSVC_LEASE_SECONDS": "30"})
    yield srv
    assert stop_server(srv) == 0, srv.log.read_text()[-3000:]


def test_cancel_during_exhaustive_search_stops_the_cpu(stop_server_: Server, datasets) -> None:
    with stop_server_.client() as c:
        r = submit(c, image_files(left_images(datasets)), LONG_SEARCH)
        assert r.status_code == 202, r.text
        jid = r.json()["id"]
        _wait_stage(c, jid, "subset")
        (worker,) = _live_worker_pids(stop_server_)
        t0 = time.monotonic()
        c0 = _tree_cpu_seconds(worker)
        time.sleep(1.0)
        busy = _tree_cpu_seconds(worker) - c0
        assert busy > 0.05, f"the search is not running ({busy:.2f} CPU s in 1 s)"
        assert c.post(f"/api/v1/calibrations/{jid}/cancel").json()["status"] == "cancelled"
        time.sleep(max(0.0, 2.0 - (time.monotonic() - t0 - 1.0)))  # 2 s after the cancel
        c1 = _tree_cpu_seconds(worker)
        time.sleep(2.0)
        after = _tree_cpu_seconds(worker) - c1
        assert after < 0.2, f"worker tree still used {after:.2f} CPU s in the 2 s after stopping"
        assert c.get(f"/api/v1/calibrations/{jid}").json()["status"] == "cancelled"
        # the worker is still the same process and runs the next job
        assert _live_worker_pids(stop_server_) == [worker]
        r = submit(c, image_files(left_images(datasets, 5)), {"board": BOARD, "subset": {"method": "none"}})
        assert wait_done(c, r.json()["id"])["status"] == "succeeded"


def test_max_run_seconds_fails_with_timeout_and_replaces_the_worker(stop_server_: Server, datasets) -> None:
    with stop_server_.client() as c:
        (before,) = _live_worker_pids(stop_server_)
        r = submit(c, image_files(left_images(datasets)), {**LONG_SEARCH, "max_run_seconds": 1})  # the whole job takes ~3 s idle
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"], timeout=120)
        assert job["status"] == "failed" and job["error"]["code"] == "timeout", job
        assert job["error"]["detail"]["max_run_seconds"] == 1
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (_live_worker_pids(stop_server_) in ([], [before])):
            time.sleep(0.2)
        after = _live_worker_pids(stop_server_)
        assert len(after) == 1 and after != [before], (before, after)
        r = submit(c, image_files(left_images(datasets, 5)), {"board": BOARD, "subset": {"method": "none"}})
        assert wait_done(c, r.json()["id"])["status"] == "succeeded"

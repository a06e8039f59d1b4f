"""`calsvc serve` stopped with SIGTERM mid-job gives the job back; a restart
on the same data dir finishes it, exactly once."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from store.db import connect_data_dir
from tests.service.conftest import image_files, start_server, stop_server, submit, wait_done


@pytest.mark.slow
def test_sigterm_then_restart_finishes_job(tmp_path: Path, datasets: Path) -> None:
    data = tmp_path / "data"
    srv = start_server(data, workers=1)
    try:
        with srv.client() as c:
            # 1280x960 wide-angle views: 640x480 ones are detected in ~0.1 s with detector v4, and the job
            # could end before the SIGTERM lands
            wide = sorted((datasets / "udacity_gopro_wide_8x6").glob("GOPR*.jpg"))[:24]
            jid = submit(c, image_files(wide), {"board": "chessboard:8x6:0.025", "subset": {"method": "none"}}
                         ).json()["id"]
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                j = c.get(f"/api/v1/calibrations/{jid}").json()
                if j["status"] == "running":  # the job runs ~5 s (24 views: detection, then an OPENCV8 solve)
                    break
                time.sleep(0.05)
            else:
                raise AssertionError("the job never started")
    finally:
        t0 = time.monotonic()
        assert stop_server(srv) == 0
        stop_s = time.monotonic() - t0
    assert stop_s < 15
    conn = connect_data_dir(data)
    status, attempts = conn.execute("SELECT status, attempts FROM jobs WHERE id = ?", (jid,)).fetchone()
    conn.close()
    assert (status, attempts) == ("queued", 0)  # given back, the interrupted attempt not counted

    srv = start_server(data, workers=1)
    try:
        with srv.client() as c:
            job = wait_done(c, jid)
    finally:
        stop_server(srv)
    assert job["status"] == "succeeded" and job["attempts"] == 1
    conn = connect_data_dir(data)
    assert conn.execute("SELECT COUNT(*) FROM results WHERE job_id = ?", (jid,)).fetchone()[0] == 1
    conn.close()

"""The report is rendered on its first request, not in the job: the job
stores the report's figures (results.report_inputs_sha256); the first GET
renders the page and keeps it as a blob (results.report_sha256), later
GETs serve that blob."""
from __future__ import annotations

from typing import Any

from store.db import connect_data_dir
from tests.service.conftest import Server, image_files, left_images, submit, wait_done


def _row(server: Server, job_id: str) -> Any:
    conn = connect_data_dir(server.data_dir)
    try:
        return conn.execute("SELECT report_sha256, report_error, report_inputs_sha256 FROM results"
                            " WHERE job_id = ?", (job_id,)).fetchone()
    finally:
        conn.close()


def test_report_rendered_on_first_get_then_cached(server: Server, datasets) -> None:
    with server.client() as c:
        r = submit(c, image_files(left_images(datasets, 8)), {"board": "chessboard:9x6:0.025",
                                                              "subset": {"method": "none"}})
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"])
        assert job["status"] == "succeeded", job
        row = _row(server, job["id"])
        assert row["report_sha256"] is None and row["report_error"] is None  # the job rendered nothing
        assert row["report_inputs_sha256"] is not None
        assert (server.data_dir / "blobs" / row["report_inputs_sha256"][:2]).is_dir()

        first = c.get(f"/reports/{job['id']}")
        assert first.status_code == 200, first.text[:500]
        assert first.headers["content-type"].startswith("text/html")
        page = first.text
        assert "left01.jpg" in page and f"{job['result']['cameras'][0]['rms_px']:.4g} px" in page
        cached = _row(server, job["id"])["report_sha256"]
        assert cached is not None

        second = c.get(f"/reports/{job['id']}")
        assert second.status_code == 200 and second.text == page  # the kept page, not a new rendering
        assert _row(server, job["id"])["report_sha256"] == cached

"""Corners input, Idempotency-Key, cancel, extra report sections, exports."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from store.db import connect_data_dir
from store.results import put_report_section
from tests.service.conftest import BOARD, Server, assert_error_shape, image_files, left_images, submit, wait_done


@pytest.fixture(scope="module")
def done_job(server: Server, datasets: Path) -> dict:
    with server.client() as c:
        job = wait_done(c, submit(c, image_files(left_images(datasets, 6))).json()["id"])
    assert job["status"] == "succeeded", job
    return job


def test_corners_roundtrip(server: Server, done_job: dict) -> None:
    """The corners.vnl a job stored, submitted as a corners job, gives the
    same calibration (no detection this time)."""
    with server.client() as c:
        r = c.get(f"/api/v1/calibrations/{done_job['id']}/corners")
        assert r.status_code == 200 and r.text.startswith("# filename x y level")
        assert r.text.count("\n") == 1 + 6 * 54
        cfg = {"board": BOARD, "imagersize": [640, 480]}
        job = wait_done(c, submit(c, [("corners", ("corners.vnl", r.content, "text/plain"))], cfg).json()["id"])
    assert job["status"] == "succeeded", job["error"]
    assert job["input"] == "corners"
    a, b = done_job["result"]["cameras"][0], job["result"]["cameras"][0]
    assert b["intrinsics"][0] == pytest.approx(a["intrinsics"][0], rel=1e-3)
    assert b["rms_px"] == pytest.approx(a["rms_px"], rel=1e-2)


def test_bad_corners_file(server: Server) -> None:
    with server.client() as c:
        cfg = {"board": BOARD, "imagersize": [640, 480]}
        err = assert_error_shape(submit(c, [("corners", ("c.vnl", b"# filename x y level\na.jpg 1 2 0\n", "text/plain"))],
                                        cfg), 422, "invalid_corners")
        assert "c.vnl" in err["message"]
        # a one-line file must not be taken for a path on the server
        assert_error_shape(submit(c, [("corners", ("c.vnl", b"/etc/passwd", "text/plain"))], cfg), 422)
        assert_error_shape(submit(c, [("corners", ("c.vnl", b"x", "text/plain"))], {"board": BOARD}), 422,
                           "invalid_config")


def test_idempotency_key(server: Server, datasets: Path) -> None:
    files = image_files(left_images(datasets, 2))
    with server.client() as c:
        r1 = submit(c, files, headers={"Idempotency-Key": "abc-1"})
        r2 = submit(c, files, headers={"Idempotency-Key": "abc-1"})
        assert r1.status_code == 202 and r2.status_code == 200 and r1.json()["id"] == r2.json()["id"]
        r3 = submit(c, image_files(left_images(datasets, 3)), headers={"Idempotency-Key": "abc-1"})
        err = assert_error_shape(r3, 409, "idempotency_conflict")
        assert err["detail"]["job_id"] == r1.json()["id"]
        wait_done(c, r1.json()["id"])


def test_cancel(server: Server, datasets: Path) -> None:
    with server.client() as c:
        jid = submit(c, image_files(left_images(datasets, 8))).json()["id"]
        r = c.post(f"/api/v1/calibrations/{jid}/cancel")
        assert r.status_code == 200 and r.json()["status"] == "cancelled"
        assert_error_shape(c.post(f"/api/v1/calibrations/{jid}/cancel"), 409, "already_finished")
        job = wait_done(c, jid)
    assert job["status"] == "cancelled"
    conn = connect_data_dir(server.data_dir)
    try:  # a worker that was already running it wrote no results
        assert conn.execute("SELECT COUNT(*) FROM results WHERE job_id = ?", (jid,)).fetchone()[0] == 0
    finally:
        conn.close()


def test_report_sections_appended(server: Server, done_job: dict) -> None:
    conn = connect_data_dir(server.data_dir)
    try:
        put_report_section(conn, done_job["id"], "z-second", "<section id='s2'>second</section>", position=2)
        put_report_section(conn, done_job["id"], "a-first", "<section id='s1'>first</section>", position=1)
    finally:
        conn.close()
    with server.client() as c:
        html = c.get(f"/reports/{done_job['id']}").text
    i1, i2, end = html.find("id='s1'"), html.find("id='s2'"), html.lower().rfind("</body>")
    assert 0 < i1 < i2 < end


@pytest.mark.parametrize("fmt,key", [("ros", "camera_matrix"), ("kalibr", "cam0")])
def test_other_exports(server: Server, done_job: dict, fmt: str, key: str) -> None:
    with server.client() as c:
        r = c.get(f"/api/v1/calibrations/{done_job['id']}/model/0", params={"format": fmt})
        assert r.status_code == 200, r.text
        assert key in yaml.safe_load(r.text)
        assert_error_shape(c.get(f"/api/v1/calibrations/{done_job['id']}/model/0", params={"format": "bmp"}),
                           422, "unsupported_format")
        assert_error_shape(c.get(f"/api/v1/calibrations/{done_job['id']}/model/1"), 404, "not_found")

"""Re-running a stored calibration with changed options (README, Using it: follow-ups): no new
upload, no new detection (measured: the detector's own progress rows and
the wall time), the same config reproduces the parent bit for bit, and the
child's report compares both with a projection-difference map."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from tests.followups.conftest import BOARD, Server, assert_error_shape, db, image_files, submit, wait_done

N_IMAGES = 8


def _timed_wait(c, job_id: str) -> tuple[dict, float]:
    t0 = time.monotonic()
    job = wait_done(c, job_id)
    return job, time.monotonic() - t0


@pytest.fixture(scope="module")
def parent(dserver: Server, datasets: Path) -> dict:
    paths = sorted((datasets / "opencv_samples_stereo_9x6").glob("left*.jpg"))[:N_IMAGES]
    with dserver.client() as c:
        t0 = time.monotonic()
        r = submit(c, image_files(paths), {"board": BOARD})
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    job["_seconds"] = time.monotonic() - t0
    return job


def _detect_rows(server: Server, job_id: str) -> list[tuple[int, int]]:
    conn = db(server)
    try:
        return [(r["done"], r["total"]) for r in conn.execute(
            "SELECT done, total FROM job_progress WHERE job_id = ? AND stage = 'detect'", (job_id,))]
    finally:
        conn.close()


def _seconds_before_solve(server: Server, job_id: str) -> float:
    """From the claim to the solve's start (load + corner detection), from
    the job's own progress rows."""
    conn = db(server)
    try:
        started = conn.execute("SELECT started_at FROM jobs WHERE id = ?", (job_id,)).fetchone()[0]
        solve = conn.execute("SELECT MIN(at) FROM job_progress WHERE job_id = ? AND stage = 'solve'",
                             (job_id,)).fetchone()[0]
    finally:
        conn.close()
    return solve - started


def test_rerun_other_lens_model_reuses_corners(dserver: Server, parent: dict) -> None:
    with dserver.client() as c:
        t0 = time.monotonic()
        r = c.post(f"/api/v1/calibrations/{parent['id']}/rerun", json={"config": {"lensmodel": "LENSMODEL_OPENCV4"}})
        assert r.status_code == 202, r.text
        assert r.headers["location"] == f"/api/v1/calibrations/{r.json()['id']}"
        child = wait_done(c, r.json()["id"])
        child_s = time.monotonic() - t0
        assert child["status"] == "succeeded", child["error"]
        html = c.get(f"/reports/{child['id']}").text
        parent_html = c.get(f"/reports/{parent['id']}").text
        derived = c.get(f"/api/v1/calibrations/{parent['id']}/derived").json()
    pre_parent, pre_child = _seconds_before_solve(dserver, parent["id"]), _seconds_before_solve(dserver, child["id"])
    print(f"\nwall: parent (upload + detect + solve + report) {parent['_seconds']:.2f} s, re-run with "
          f"LENSMODEL_OPENCV4 (+ projection diff + comparison) {child_s:.2f} s; claim -> solve start: "
          f"parent {pre_parent:.3f} s, re-run {pre_child:.3f} s")
    # no re-detection: the detector reported 8 images for the parent, none for the child
    assert parent["result"]["provenance"]["detector_calls"] == N_IMAGES
    assert max(d for d, _ in _detect_rows(dserver, parent["id"])) == N_IMAGES
    assert child["result"]["provenance"]["detector_calls"] == 0
    assert _detect_rows(dserver, child["id"]) == []
    assert child["result"]["provenance"]["corners_source"] == f"parent:{parent['id']}"
    # the claim -> solve times are printed, not asserted: with detector v4 the parent's 8 detections take
    # ~0.3 s, within the noise of a loaded CI machine; detector_calls and the detect rows above prove no re-detection
    # no re-upload: the child's inputs are the parent's blobs
    conn = db(dserver)
    try:
        q = "SELECT camera, idx, name, sha256 FROM job_inputs WHERE job_id = ? ORDER BY camera, idx"
        assert [tuple(r) for r in conn.execute(q, (child["id"],))] == [tuple(r) for r in conn.execute(q, (parent["id"],))]
        assert tuple(conn.execute("SELECT kind, parent_id FROM jobs WHERE id = ?", (child["id"],)).fetchone()) == \
            ("calibration", parent["id"])
    finally:
        conn.close()
    assert (child["kind"], child["parent_id"]) == ("calibration", parent["id"])  # the API shows the lineage
    assert parent["parent_id"] is None
    # the merged config: only the lens model changed
    assert child["config"] == {**parent["config"], "lensmodel": "LENSMODEL_OPENCV4"}
    rr = child["result"]["rerun"]
    assert rr["config_changes"] == [{"key": "lensmodel", "before": "LENSMODEL_OPENCV8", "after": "LENSMODEL_OPENCV4"}]
    cam = child["result"]["cameras"][0]
    assert cam["lensmodel"] == "LENSMODEL_OPENCV4" and len(cam["intrinsics"]) == 8
    assert cam["intrinsics"][0] == pytest.approx(parent["result"]["cameras"][0]["intrinsics"][0], rel=0.01)
    # two different lens models project differently somewhere, but alike near the centre
    diff = rr["projection_diff_px"][0]
    assert diff["max"] > 0.05 and diff["median"] < 1.0, diff
    assert "Re-run: what changed" in html and "class='projection-diff'" in html
    assert "LENSMODEL_OPENCV4" in html and html.count("class='rerun-side-by-side'") == 1
    assert [k["id"] for k in derived["children"]] == [child["id"]]
    assert f"<a href='/reports/{child['id']}'>" in parent_html and "lensmodel = LENSMODEL_OPENCV4" in parent_html


def test_rerun_same_config_reproduces_parent(dserver: Server, parent: dict) -> None:
    with dserver.client() as c:
        r = c.post(f"/api/v1/calibrations/{parent['id']}/rerun", json={"config": {}})
        assert r.status_code == 202, r.text
        child = wait_done(c, r.json()["id"])
    assert child["status"] == "succeeded", child["error"]
    a = np.array(parent["result"]["cameras"][0]["intrinsics"])
    b = np.array(child["result"]["cameras"][0]["intrinsics"])
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=0)
    assert child["result"]["cameras"][0]["rms_px"] == pytest.approx(parent["result"]["cameras"][0]["rms_px"], rel=1e-12)
    assert child["result"]["rerun"]["config_changes"] == []
    # identical models; mrcal's fitted implied rotation leaves ~1e-5 px (measured 1.2e-5)
    assert child["result"]["rerun"]["projection_diff_px"][0]["max"] < 1e-3


def test_rerun_with_another_board_detects_again(dserver: Server, parent: dict) -> None:
    """A changed board is the one case the stored corners cannot serve."""
    with dserver.client() as c:
        r = c.post(f"/api/v1/calibrations/{parent['id']}/rerun", json={"config": {"board": "chessboard:9x6:0.05"}})
        assert r.status_code == 202, r.text
        child = wait_done(c, r.json()["id"])
    assert child["status"] == "succeeded", child["error"]
    assert child["result"]["provenance"]["detector_calls"] == N_IMAGES
    assert child["result"]["provenance"]["corners_source"] == "detected"
    # twice the square size: the same intrinsics (the board distances double instead)
    assert child["result"]["cameras"][0]["intrinsics"][0] == pytest.approx(
        parent["result"]["cameras"][0]["intrinsics"][0], rel=1e-6)


def test_rerun_refusals(dserver: Server, parent: dict) -> None:
    with dserver.client() as c:
        base = f"/api/v1/calibrations/{parent['id']}/rerun"
        assert_error_shape(c.post("/api/v1/calibrations/0123abc/rerun", json={"config": {}}), 404, "not_found")
        err = assert_error_shape(c.post(base, json={"config": {"lensmodel": "LENSMODEL_NOPE"}}), 422, "invalid_config")
        assert "lensmodel" in err["message"]
        assert_error_shape(c.post(base, json={"config": {"mode": "stereo"}}), 422, "invalid_config")
        assert_error_shape(c.post(base, json={"config": {"no_such_key": 1}}), 422, "invalid_config")
        assert_error_shape(c.post(base, json={"config": []}), 422)

"""Stereo error model and stereo self-calibration of a
real stereo calibration (opencv_samples_stereo_9x6, cam0 = left, cam1 =
right) through the real server and workers."""
from __future__ import annotations

import io
import json
from pathlib import Path

import mrcal
import numpy as np
import pytest

from tests.followups.conftest import BOARD, Server, assert_error_shape, db, image_files, stereo_paths, submit, wait_done

N_PAIRS = 8
DRIFT_RAD = np.array([0.002, -0.0015, 0.001])  # a rotation of camera 1 about its centre, 0.154 deg


@pytest.fixture(scope="module")
def rig(dserver: Server, datasets: Path) -> dict:
    left, right = stereo_paths(datasets, N_PAIRS)
    with dserver.client() as c:
        r = submit(c, image_files(left, "cam0") + image_files(right, "cam1"), {"board": BOARD, "mode": "stereo"})
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"], timeout=300)
    assert job["status"] == "succeeded", job["error"]
    return job


def _models(c, job_id: str) -> list[mrcal.cameramodel]:
    out = []
    for cam in (0, 1):
        r = c.get(f"/api/v1/calibrations/{job_id}/model/{cam}")
        assert r.status_code == 200, r.text
        out.append(mrcal.cameramodel(io.StringIO(r.text)))
    return out


def _rt10(m0: mrcal.cameramodel, m1: mrcal.cameramodel) -> np.ndarray:
    return mrcal.compose_rt(m1.extrinsics_rt_fromref(), m0.extrinsics_rt_toref())


def _angle_deg(ra: np.ndarray, rb: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(mrcal.compose_r(ra, -rb))))


def _check_contract(doc: dict) -> None:
    """The document keys the stereo-errors contract names (`calsvc stereo-errors --json`)."""
    mf = doc["misalignment_field"]
    assert len(mf["coefficients"]) == 15 and all(np.isfinite(mf["coefficients"]))
    for k in ("rms_px", "max_abs_px", "residual_rms_px"):
        assert isinstance(mf[k], float) and np.isfinite(mf[k]), k
    for s in ("foreshortening", "misalignment"):
        assert {"mean", "std"} <= set(doc["sensitivity"][s])
        assert np.isfinite(doc["sensitivity"][s]["mean"]) and doc["sensitivity"][s]["std"] > 0  # maps are signed
    assert isinstance(doc["bias"], dict) and doc["bias"]
    assert isinstance(doc["predicted_disparity_error_px"], dict)
    assert doc["predicted_disparity_error_px"]["mean"] > 0


def test_error_model_from_an_uploaded_pair(dserver: Server, rig: dict, datasets: Path) -> None:
    left, right = stereo_paths(datasets, 13)
    with dserver.client() as c:
        url = f"/api/v1/calibrations/{rig['id']}/stereo-error-model"
        err = assert_error_shape(c.get(url), 404, "no_error_model")
        assert err["detail"] == {"pending_jobs": []}
        r = c.post(url, files=image_files(left[-1:], "left") + image_files(right[-1:], "right"),
                   data={"options": json.dumps({"num_disparities": 48})})
        assert r.status_code == 202, r.text
        sem = wait_done(c, r.json()["id"], timeout=240)
        assert sem["status"] == "succeeded", sem["error"]
        got = c.get(url)
        assert got.status_code == 200 and got.headers["x-calsvc-job"] == sem["id"]
        html = c.get(f"/reports/{rig['id']}").text
        own = c.get(f"/reports/{sem['id']}")
    doc = got.json()
    _check_contract(doc)
    assert doc == sem["result"]["stereo_error_model"]  # the API returns what the job stored
    assert doc["rig"]["n_pairs"] == 1 and doc["options"]["num_disparities"] == 48
    assert doc["rig"]["baseline_m"] == pytest.approx(rig["result"]["stereo"]["baseline_m"], rel=0.05)
    assert sem["result"]["provenance"]["pairs_source"] == "uploaded"
    # the calibration's report now has the section with its six maps
    assert "Stereo error model" in html
    for key in ("foreshortening_sensitivity", "misalignment_sensitivity", "misalignment_field",
                "misalignment_field_after", "predicted_disparity_error_px", "predicted_range_error_m"):
        assert f"data-map='{key}'" in html, key
    assert own.status_code == 200 and "data-map='predicted_range_error_m'" in own.text
    conn = db(dserver)
    try:
        row = conn.execute("SELECT calibration_id FROM stereo_error_models WHERE job_id = ?", (sem["id"],)).fetchone()
        assert row[0] == rig["id"]
    finally:
        conn.close()


def test_error_model_falls_back_to_calibration_pairs(dserver: Server, rig: dict) -> None:
    with dserver.client() as c:
        r = c.post(f"/api/v1/calibrations/{rig['id']}/stereo-error-model")
        assert r.status_code == 202, r.text
        sem = wait_done(c, r.json()["id"], timeout=240)
        assert sem["status"] == "succeeded", sem["error"]
        doc = c.get(f"/api/v1/calibrations/{rig['id']}/stereo-error-model").json()
    _check_contract(doc)
    assert doc["rig"]["n_pairs"] == 2  # the newest model is this one, from 2 stored pairs
    assert sem["result"]["provenance"]["pairs_source"].startswith("calibration images")


def test_selfcal_makes_a_new_rig_version(dserver: Server, rig: dict) -> None:
    """Raw correspondences synthesised from the stored rig with camera 1
    rotated by DRIFT_RAD: the selfcal version's extrinsics move by that."""
    with dserver.client() as c:
        m0, m1 = _models(c, rig["id"])
        old1 = c.get(f"/api/v1/calibrations/{rig['id']}/model/1").text
    rt10 = _rt10(m0, m1)
    rt10_true = mrcal.compose_rt(np.r_[DRIFT_RAD, 0, 0, 0], rt10)
    rng = np.random.default_rng(0)
    w, h = m0.imagersize()
    n = 2000
    q0 = np.c_[rng.uniform(30, w - 30, n), rng.uniform(30, h - 30, n)]
    p0 = mrcal.unproject(q0, *m0.intrinsics(), normalize=True) * rng.uniform(1.0, 10.0, n)[:, None]
    q1 = mrcal.project(mrcal.transform_point_rt(rt10_true, p0), *m1.intrinsics()) + rng.normal(scale=0.3, size=(n, 2))
    ok = (q1[:, 0] > 0) & (q1[:, 0] < w - 1) & (q1[:, 1] > 0) & (q1[:, 1] < h - 1)
    table = "u_l,v_l,u_r,v_r\n" + "\n".join(",".join(f"{v:.6f}" for v in row) for row in np.c_[q0, q1][ok])
    with dserver.client() as c:
        r = c.post(f"/api/v1/calibrations/{rig['id']}/selfcal",
                   files=[("correspondences", ("corr.csv", table.encode(), "text/csv"))],
                   data={"options": json.dumps({"coords": "raw", "sigma_px": 0.5})})
        assert r.status_code == 202, r.text
        sc = wait_done(c, r.json()["id"])
        assert sc["status"] == "succeeded", sc["error"]
        n0, n1 = _models(c, sc["id"])
        parent_again = c.get(f"/api/v1/calibrations/{rig['id']}/model/1").text
        derived = c.get(f"/api/v1/calibrations/{rig['id']}/derived").json()
        html = c.get(f"/reports/{rig['id']}").text
    doc = sc["result"]["selfcal"]
    drift_deg = float(np.degrees(np.linalg.norm(DRIFT_RAD)))
    print(f"\nselfcal: rotation change {doc['rotation_change_deg']:.4f} deg (drift {drift_deg:.4f} deg), "
          f"n = {doc['n_used']}, reduced chi2 {doc['reduced_chi2']:.3f}, MPE {doc['mpe_px']:.3f} px")
    assert doc["n_used"] == int(ok.sum())
    assert doc["rotation_change_deg"] == pytest.approx(drift_deg, abs=0.02)
    new_rt10 = _rt10(n0, n1)
    assert _angle_deg(new_rt10[:3], rt10_true[:3]) < 0.02  # the drift is recovered ...
    assert _angle_deg(rt10[:3], rt10_true[:3]) > 0.15  # ... and it was real
    assert np.linalg.norm(new_rt10[3:]) == pytest.approx(np.linalg.norm(rt10[3:]), rel=1e-9)  # baseline fixed
    np.testing.assert_allclose(n1.intrinsics()[1], m1.intrinsics()[1], rtol=1e-12)
    assert sc["result"]["stereo"]["rt_cam1_cam0"] == pytest.approx(list(new_rt10), abs=1e-9)
    # a new version of the rig; the old one is kept
    assert sc["result"]["calibration_version"] == {"root_id": rig["id"], "version": 2, "parent_id": rig["id"]}
    assert parent_again == old1
    assert [v["version"] for v in derived["versions"]["versions"]][-1] == 2
    assert derived["versions"]["versions"][-1]["job_id"] == sc["id"]
    assert sc["id"] in [k["id"] for k in derived["children"] if k["kind"] == "selfcal"]
    assert f"Self-calibration job <a href='/reports/{sc['id']}'>" in html


def test_selfcal_from_image_pairs(dserver: Server, rig: dict, datasets: Path) -> None:
    """Raw left/right pairs: the worker extracts and refines the
    correspondences itself; the result is the rig's next version."""
    left, right = stereo_paths(datasets, 3)
    with dserver.client() as c:
        before = c.get(f"/api/v1/calibrations/{rig['id']}/derived").json()["versions"]["versions"]
        r = c.post(f"/api/v1/calibrations/{rig['id']}/selfcal",
                   files=image_files(left, "left") + image_files(right, "right"))
        assert r.status_code == 202, r.text
        sc = wait_done(c, r.json()["id"])
        assert sc["status"] == "succeeded", sc["error"]
        after = c.get(f"/api/v1/calibrations/{sc['id']}/derived").json()
    doc = sc["result"]["selfcal"]
    assert doc["n_available"] >= 50 and doc["n_used"] == doc["n_available"]
    assert np.array(doc["prediction_surface"]).shape == (25, 25)
    # chessboards are poor scenes, but the rig is freshly calibrated: a small change
    assert doc["rotation_change_deg"] < 1.0
    assert sc["result"]["calibration_version"]["version"] == before[-1]["version"] + 1
    assert after["kind"] == "selfcal" and after["parent_id"] == rig["id"]
    assert after["versions"]["version"] == before[-1]["version"] + 1


def test_stereo_rerun_splits_the_stored_corners_by_camera(dserver: Server, rig: dict) -> None:
    with dserver.client() as c:
        r = c.post(f"/api/v1/calibrations/{rig['id']}/rerun", json={"config": {"lensmodel": "LENSMODEL_OPENCV4"}})
        assert r.status_code == 202, r.text
        child = wait_done(c, r.json()["id"], timeout=240)
        assert child["status"] == "succeeded", child["error"]
        sem_jobs = [k for k in c.get(f"/api/v1/calibrations/{rig['id']}/derived").json()["children"]
                    if k["kind"] == "stereo_error_model"]
        if sem_jobs:  # a follow-up job is not a calibration: no re-run of it
            assert_error_shape(c.post(f"/api/v1/calibrations/{sem_jobs[0]['id']}/rerun", json={"config": {}}),
                               422, "not_a_calibration")
    res = child["result"]
    assert res["provenance"]["detector_calls"] == 0
    assert res["provenance"]["corners_source"] == f"parent:{rig['id']}"
    assert [cam["lensmodel"] for cam in res["cameras"]] == ["LENSMODEL_OPENCV4"] * 2
    for cam in (0, 1):
        assert res["cameras"][cam]["images_used"] == rig["result"]["cameras"][cam]["images_used"]
        assert res["cameras"][cam]["intrinsics"][0] == pytest.approx(
            rig["result"]["cameras"][cam]["intrinsics"][0], rel=0.01)
    assert [d["camera"] for d in res["rerun"]["projection_diff_px"]] == [0, 1]
    assert res["stereo"]["baseline_m"] == pytest.approx(rig["result"]["stereo"]["baseline_m"], rel=0.02)


def test_mono_and_bad_requests_are_refused(dserver: Server, rig: dict, datasets: Path) -> None:
    with dserver.client() as c:
        mono = submit(c, image_files(stereo_paths(datasets, 3)[0]), {"board": BOARD}).json()["id"]
        for method, path in (("GET", "stereo-error-model"), ("POST", "stereo-error-model"), ("POST", "selfcal")):
            assert_error_shape(c.request(method, f"/api/v1/calibrations/{mono}/{path}"), 422, "not_stereo")
        c.post(f"/api/v1/calibrations/{mono}/cancel")
        sc = f"/api/v1/calibrations/{rig['id']}/selfcal"
        assert_error_shape(c.post(sc), 422, "invalid_request")
        err = assert_error_shape(c.post(sc, files=[("correspondences", ("c.csv", b"1,2,3\n4,5,6\n", "text/csv"))]),
                                 422, "invalid_correspondences")
        assert "c.csv line 1" in err["message"]
        assert_error_shape(c.post(sc, files=[("correspondences", ("c.csv", b"1,2,3,4\n", "text/csv"))],
                                  data={"options": json.dumps({"bogus": 1})}), 422, "invalid_options")
        assert_error_shape(c.post(f"/api/v1/calibrations/{rig['id']}/stereo-error-model",
                                  data={"options": "{not json"}), 422, "invalid_options")
        assert_error_shape(c.post("/api/v1/calibrations/feedbeef/selfcal"), 404, "not_found")

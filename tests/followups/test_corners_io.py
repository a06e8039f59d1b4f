"""Corner files in and out (README, Using it: follow-ups) and what every result stores to be
reproduced: the corners.vnl a job exports feeds mrcal-calibrate-cameras
and, submitted as a corners-only job, gives the image job's calibration."""
from __future__ import annotations

import hashlib
import io
import json
import subprocess
import sys
from pathlib import Path

import mrcal
import numpy as np
import pytest

from calib.boards import parse_board
from calib.io.corners_vnl import read_corners_vnl, write_corners_vnl
from calib.mono.mrcal_solve import estimate_focal_px, observations_array
from calib.testing import inject
from tests.followups.conftest import BOARD, Server, image_files, submit, wait_done

N_IMAGES = 13


@pytest.fixture(scope="module")
def image_job(dserver: Server, datasets: Path) -> tuple[dict, list[Path]]:
    paths = sorted((datasets / "opencv_samples_stereo_9x6").glob("left*.jpg"))[:N_IMAGES]
    with dserver.client() as c:
        job = wait_done(c, submit(c, image_files(paths), {"board": BOARD}).json()["id"])
    assert job["status"] == "succeeded", job["error"]
    return job, paths


def test_corners_only_job_equals_image_job(dserver: Server, image_job: tuple[dict, list[Path]]) -> None:
    job, _ = image_job
    with dserver.client() as c:
        vnl = c.get(f"/api/v1/calibrations/{job['id']}/corners")
        assert vnl.status_code == 200 and vnl.text.startswith("# filename x y level\n")
        cfg = {"board": BOARD, "imagersize": [640, 480]}
        cj = wait_done(c, submit(c, [("corners", ("corners.vnl", vnl.content, "text/plain"))], cfg).json()["id"])
        again = c.get(f"/api/v1/calibrations/{cj['id']}/corners").text
    assert cj["status"] == "succeeded", cj["error"]
    assert cj["input"] == "corners" and cj["result"]["provenance"]["detector_calls"] == 0
    a, b = job["result"]["cameras"][0], cj["result"]["cameras"][0]
    np.testing.assert_allclose(b["intrinsics"], a["intrinsics"], rtol=1e-9, atol=0)
    assert b["rms_px"] == pytest.approx(a["rms_px"], rel=1e-9)
    assert b["images_used"] == a["images_used"]
    assert again == vnl.text  # the corners survive the round trip exactly


@pytest.mark.slow
def test_mrcal_calibrate_cameras_runs_on_exported_corners(dserver: Server, image_job: tuple[dict, list[Path]],
                                                          tmp_path: Path) -> None:
    """`mrcal-calibrate-cameras --corners-cache` on exactly our corners, same
    lens model, board and focal seed: the same intrinsics as our mrcal
    backend (1e-6 relative)."""
    job, _ = image_job
    with dserver.client() as c:
        (tmp_path / "corners.vnl").write_bytes(c.get(f"/api/v1/calibrations/{job['id']}/corners").content)
    ours = job["result"]["cameras"][0]
    # the focal seed our backend used (a function of the corners); a different
    # seed converges to the same optimum only to ~1e-5 in the distortion
    board = parse_board(BOARD)
    views = [v for v in read_corners_vnl(tmp_path / "corners.vnl", board, (640, 480)) if v.usable]
    focal = estimate_focal_px(observations_array(views, board), board, (640, 480))
    tool = Path(sys.executable).parent / "mrcal-calibrate-cameras"
    cmd = [str(tool), "--corners-cache", "corners.vnl", "--lensmodel", ours["lensmodel"],
           "--focal", repr(float(focal)), "--object-spacing", "0.025", "--object-width-n", "9",
           "--object-height-n", "6", "--imagersize", "640", "480", "--outdir", str(tmp_path), "*"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    theirs = mrcal.cameramodel(str(tmp_path / "camera-0.cameramodel"))
    assert theirs.intrinsics()[0] == ours["lensmodel"]
    np.testing.assert_allclose(ours["intrinsics"][:4], theirs.intrinsics()[1][:4], rtol=1e-6)
    np.testing.assert_allclose(ours["intrinsics"][4:], theirs.intrinsics()[1][4:], rtol=1e-6, atol=1e-9)


def test_result_stores_its_provenance(image_job: tuple[dict, list[Path]]) -> None:
    job, paths = image_job
    prov = job["result"]["provenance"]
    assert [i["sha256"] for i in prov["inputs"]] == [hashlib.sha256(p.read_bytes()).hexdigest() for p in paths]
    assert [i["name"] for i in prov["inputs"]] == [p.name for p in paths]
    assert len(prov["inputs_sha256"]) == 64
    assert prov["config"] == job["config"] and prov["config"]["lensmodel"] == "LENSMODEL_OPENCV8"
    assert prov["seeds"] == {"config.seed": 0, "config.subset.seed": 0}
    assert prov["versions"]["mrcal"].startswith("2.5") and prov["versions"]["numpy"] == np.__version__
    assert prov["versions"]["opencv"] and prov["corners_source"] == "detected"
    assert prov["detector_calls"] == N_IMAGES and prov["job_id"] == job["id"]


def test_corner_level_fault_injection_through_a_corners_file(dserver: Server,
                                                             image_job: tuple[dict, list[Path]]) -> None:
    """The exported corners, one view mis-ordered (snake order) and one with
    1.5 px corner noise, submitted as a corners job with the subset search:
    exactly those two views are dropped and the clean calibration comes back."""
    job, _ = image_job
    board = parse_board(BOARD)
    with dserver.client() as c:
        text = c.get(f"/api/v1/calibrations/{job['id']}/corners").text
        views = read_corners_vnl(io.StringIO(text), board, (640, 480))
        rng = np.random.default_rng(7)
        views[3] = inject.misordered(views[3], board)
        views[7] = inject.noisy(views[7], 1.5, rng)
        bad = write_corners_vnl(views, board)
        cfg = {"board": BOARD, "imagersize": [640, 480], "subset": {"method": "mcm+det"}}
        cj = wait_done(c, submit(c, [("corners", ("bad.vnl", bad.encode(), "text/plain"))], cfg).json()["id"])
    assert cj["status"] == "succeeded", cj["error"]
    sub = cj["result"]["subset"]
    assert {d["image"] for d in sub["dropped"]} == {views[3].name, views[7].name}, sub["dropped"]
    assert views[3].name not in sub["chosen"] and views[7].name not in sub["chosen"]
    clean = np.array(job["result"]["cameras"][0]["intrinsics"][:4])
    got = np.array(cj["result"]["cameras"][0]["intrinsics"][:4])
    np.testing.assert_allclose(got, clean, rtol=5e-3)  # 11 of 13 clean views: measured within 0.1 %


def test_cli_calibrate_on_exported_corners(dserver: Server, image_job: tuple[dict, list[Path]],
                                           tmp_path: Path) -> None:
    """`calsvc calibrate --corners FILE --imagersize W H` on the exported
    corners gives the service's calibration (no server, no images)."""
    job, _ = image_job
    with dserver.client() as c:
        (tmp_path / "corners.vnl").write_bytes(c.get(f"/api/v1/calibrations/{job['id']}/corners").content)
    calsvc = Path(sys.executable).parent / "calsvc"
    r = subprocess.run([str(calsvc), "calibrate", "--board", BOARD, "--corners", "corners.vnl", "--imagersize",
                        "640", "480", "--json", "-q"], cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    cli = json.loads(r.stdout)["cameras"][0]
    np.testing.assert_allclose(cli["intrinsics"], job["result"]["cameras"][0]["intrinsics"], rtol=1e-9, atol=0)

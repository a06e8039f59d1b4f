"""Stereo uploads: cam0 + cam1, paired by view number in the file names
(calib.stereo.pairing; by order only when config.pairing asks for it)."""
from __future__ import annotations

import io
import zipfile
from pathlib import Path

import mrcal
import pytest

from store.db import connect_data_dir
from tests.service.conftest import BOARD, Server, assert_error_shape, image_files, submit, wait_done


def _pairs(datasets: Path, n: int) -> tuple[list[Path], list[Path]]:
    d = datasets / "opencv_samples_stereo_9x6"
    return sorted(d.glob("left*.jpg"))[:n], sorted(d.glob("right*.jpg"))[:n]


def test_cam1_reordered_by_name(server: Server, datasets: Path) -> None:
    left, right = _pairs(datasets, 13)
    with server.client() as c:
        r = submit(c, image_files(left, "cam0") + image_files(right[::-1], "cam1"), {"board": BOARD, "mode": "stereo"})
        assert r.status_code == 202, r.text
        jid = r.json()["id"]
        conn = connect_data_dir(server.data_dir)
        rows = conn.execute("SELECT camera, idx, name FROM job_inputs WHERE job_id = ? ORDER BY camera, idx",
                            (jid,)).fetchall()
        conn.close()
        cam0 = [n for cam, _, n in rows if cam == 0]
        cam1 = [n for cam, _, n in rows if cam == 1]
        assert cam0 == [p.name for p in left]
        assert cam1 == [p.name.replace("left", "right") for p in left]  # uploaded reversed, stored paired
        assert c.post(f"/api/v1/calibrations/{jid}/cancel").status_code in (200, 409)


def _stored_pairs(server: Server, jid: str) -> list[tuple[str, str]]:
    conn = connect_data_dir(server.data_dir)
    rows = conn.execute("SELECT camera, idx, name FROM job_inputs WHERE job_id = ? ORDER BY camera, idx",
                        (jid,)).fetchall()
    conn.close()
    return list(zip([n for cam, _, n in rows if cam == 0], [n for cam, _, n in rows if cam == 1], strict=True))


def test_http_and_cli_pair_the_same_files_the_same_way(server: Server, datasets: Path, tmp_path: Path) -> None:
    """The mis-paired rig example: cam0 left1..left11, cam1 right01..right11 uploaded
    in reverse order. Both paths use calib.stereo.pairing and pair view N
    with view N; config.pairing = "order" pairs by upload order instead."""
    import argparse

    from service import cli_calibrate

    left, right = _pairs(datasets, 11)
    cam0, cam1 = [], []
    for i, (a, b) in enumerate(zip(left, right, strict=True), start=1):
        cam0.append(tmp_path / f"left{i}.jpg")
        cam1.append(tmp_path / f"right{i:02d}.jpg")
        cam0[-1].write_bytes(a.read_bytes())
        cam1[-1].write_bytes(b.read_bytes())
    expected = [(f"left{i}.jpg", f"right{i:02d}.jpg") for i in range(1, 12)]
    with server.client() as c:
        r = submit(c, image_files(cam0, "cam0") + image_files(cam1[::-1], "cam1"), {"board": BOARD, "mode": "stereo"})
        assert r.status_code == 202, r.text
        assert _stored_pairs(server, r.json()["id"]) == expected
        assert c.post(f"/api/v1/calibrations/{r.json()['id']}/cancel").status_code in (200, 409)
        r = submit(c, image_files(cam0, "cam0") + image_files(cam1[::-1], "cam1"),
                   {"board": BOARD, "mode": "stereo", "pairing": "order"})
        assert r.status_code == 202, r.text
        assert _stored_pairs(server, r.json()["id"]) == list(zip([p.name for p in cam0],
                                                                 [p.name for p in cam1[::-1]], strict=True))
        assert c.post(f"/api/v1/calibrations/{r.json()['id']}/cancel").status_code in (200, 409)
        # a file without a partner: 422 naming it, never a guess by position
        err = assert_error_shape(submit(c, image_files(cam0, "cam0") + image_files(cam1[:10], "cam1"),
                                        {"board": BOARD, "mode": "stereo"}), 422, "unpaired_images")
        assert err["detail"]["unpaired_cam0"] == ["left11.jpg"] and err["detail"]["unpaired_cam1"] == []
    p = argparse.ArgumentParser()
    cli_calibrate.add_parser(p.add_subparsers(dest="command"))
    args = p.parse_args(["calibrate", "--board", BOARD, "--cam0", *map(str, cam0), "--cam1", *map(str, cam1[::-1])])
    cli = cli_calibrate.collect_images(args)
    assert [(a.name, b.name) for a, b in zip(*cli, strict=True)] == expected
    args = p.parse_args(["calibrate", "--board", BOARD, "--pairing", "order", "--cam0", *map(str, cam0),
                         "--cam1", *map(str, cam1[::-1])])
    assert [b.name for b in cli_calibrate.collect_images(args)[1]] == [q.name for q in cam1[::-1]]


def test_stereo_file_set_errors(server: Server, datasets: Path) -> None:
    left, right = _pairs(datasets, 3)
    with server.client() as c:
        assert_error_shape(submit(c, image_files(left, "cam0") + image_files(right[:2], "cam1"),
                                  {"board": BOARD, "mode": "stereo"}), 422, "unpaired_images")
        assert_error_shape(submit(c, image_files(left, "cam0"), {"board": BOARD, "mode": "stereo"}), 422,
                           "invalid_request")
        assert_error_shape(submit(c, image_files(left), {"board": BOARD, "mode": "stereo"}), 422, "invalid_request")
        assert_error_shape(submit(c, image_files(left, "cam0")), 422, "invalid_request")


@pytest.mark.slow
def test_stereo_job_succeeds(server: Server, datasets: Path) -> None:
    left, right = _pairs(datasets, 13)
    with server.client() as c:
        r = submit(c, image_files(left, "cam0") + image_files(right, "cam1"), {"board": BOARD, "mode": "stereo"})
        job = wait_done(c, r.json()["id"], timeout=300)
        assert job["status"] == "succeeded", job["error"]
        assert job["images"] == [13, 13] and len(job["result"]["cameras"]) == 2
        for cam in (0, 1):
            m = c.get(f"/api/v1/calibrations/{job['id']}/model/{cam}")
            assert m.status_code == 200
            lensmodel, intr = mrcal.cameramodel(io.StringIO(m.text)).intrinsics()
            assert abs(intr[0] / 535.9 - 1) < 0.02  # both cameras of this rig have fx ~ 536 px
        # the rig in each consumer's format, read back with that consumer's parser
        jid = job["id"]
        baseline = job["result"]["stereo"]["baseline_m"]
        assert 0.07 < baseline < 0.10  # this rig's baseline is ~83 mm (3.3 squares of 25 mm)
        r = c.get(f"/api/v1/calibrations/{jid}/stereo", params={"format": "opencv-yaml"})
        assert r.status_code == 200, r.text
        import tempfile

        import cv2
        import numpy as np
        import yaml

        with tempfile.NamedTemporaryFile("w", suffix=".yml") as f:
            f.write(r.text)
            f.flush()
            fs = cv2.FileStorage(f.name, cv2.FILE_STORAGE_READ)
            T = fs.getNode("T").mat().ravel()
            assert all(fs.getNode(k).mat() is not None for k in ("R", "E", "F", "R1", "R2", "P1", "P2", "Q"))
            fs.release()
        assert abs(np.linalg.norm(T) - baseline) < 1e-6 * max(1.0, baseline) or abs(np.linalg.norm(T) / baseline - 1) < 1e-3
        kal = yaml.safe_load(c.get(f"/api/v1/calibrations/{jid}/stereo", params={"format": "kalibr"}).text)
        assert {"cam0", "cam1"} <= set(kal) and "T_cn_cnm1" in kal["cam1"]
        assert abs(np.linalg.norm(np.array(kal["cam1"]["T_cn_cnm1"])[:3, 3]) / baseline - 1) < 1e-3
        # ROS: one camera_info file per camera (single YAML documents), both in a zip by default
        for cam in (0, 1):
            ros = c.get(f"/api/v1/calibrations/{jid}/stereo", params={"format": "ros", "camera": cam})
            assert ros.status_code == 200 and f"camera-{cam}" in ros.headers["content-disposition"]
            d = yaml.safe_load(ros.text)
            assert d["camera_name"] == f"cam{cam}" and d["projection_matrix"]["cols"] == 4
        pair = c.get(f"/api/v1/calibrations/{jid}/stereo", params={"format": "ros"})
        assert pair.status_code == 200 and pair.headers["content-type"] == "application/zip"
        with zipfile.ZipFile(io.BytesIO(pair.content)) as z:
            names = sorted(z.namelist())
            assert names == [f"{jid}-camera-0.ros.yaml", f"{jid}-camera-1.ros.yaml"]
            assert [yaml.safe_load(z.read(n))["camera_name"] for n in names] == ["cam0", "cam1"]
        assert_error_shape(c.get(f"/api/v1/calibrations/{jid}/stereo", params={"format": "kalibr", "camera": 0}),
                           422)
        assert_error_shape(c.get(f"/api/v1/calibrations/{jid}/stereo", params={"format": "bogus"}), 422,
                           "unsupported_format")

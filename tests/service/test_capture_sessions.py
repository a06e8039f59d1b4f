"""Live capture sessions end to end over HTTP against a real `calsvc serve`
(uvicorn + worker processes): real frames (the OpenCV sample left camera)
streamed one by one until the session says done, finished into a
calibration job whose inputs are exactly the accepted frames."""
from __future__ import annotations

import hashlib
from pathlib import Path

import httpx
import pytest

from store.db import connect_data_dir
from tests.service.conftest import BOARD, Server, assert_error_shape, left_images, wait_done

# OPENCV4 on this camera: MPE over the whole imager falls below 5 px after
# ~6 of its views (the extrapolated corners dominate), coverage ~0.55
CONFIG = {"board": BOARD, "lensmodel": "LENSMODEL_OPENCV4", "gates": {"mpe_px": 5.0, "coverage": 0.55}}
REF_FX = 5.3591573396163199e02


def frame(c: httpx.Client, sid: str, path: Path, field: str = "image") -> httpx.Response:
    return c.post(f"/api/v1/sessions/{sid}/frames", files=[(field, (path.name, path.read_bytes(), "image/jpeg"))])


def new_session(c: httpx.Client, config: dict | None = None, **extra) -> dict:
    r = c.post("/api/v1/sessions", json={"config": config or CONFIG, **extra})
    assert r.status_code == 201, r.text
    return r.json()


@pytest.fixture(scope="module")
def finished(server: Server, datasets: Path) -> dict:
    """Stream left01.. until done; finish; wait for the job."""
    answers, sent = [], []
    with server.client() as c:
        s = new_session(c)
        sid = s["id"]
        assert s["status"] == "open" and s["state"]["views"] == 0 and s["state"]["done"] is False
        for p in left_images(datasets):
            r = frame(c, sid, p)
            assert r.status_code == 200, r.text
            a = r.json()
            answers.append(a)
            sent.append(p)
            if a["state"]["done"]:
                break
        got = c.get(f"/api/v1/sessions/{sid}").json()
        r = c.post(f"/api/v1/sessions/{sid}/finish")
        assert r.status_code == 202, r.text
        fin = r.json()
        assert r.headers["location"] == f"/api/v1/calibrations/{fin['id']}"
        job = wait_done(c, fin["job_id"], timeout=300)
        after = c.get(f"/api/v1/sessions/{sid}").json()
    return {"answers": answers, "sent": sent, "session": got, "finish": fin, "job": job, "after": after}


def test_session_reaches_done(finished: dict) -> None:
    answers = finished["answers"]
    last = answers[-1]["state"]
    assert last["done"] is True
    # done needs at least the 3 views of a first solve, and the 13 frames suffice
    assert 3 <= last["views"] <= 13
    assert last["mpe_px"] is not None and last["mpe_px"] <= 5.0
    assert last["coverage"] >= 0.55
    assert last["verdict"]["pass"] is True
    assert all(a["state"]["done"] is False for a in answers[:-1])
    views = [a["state"]["views"] for a in answers]
    assert views == sorted(views) and views[-1] == sum(a["accepted"] for a in answers)
    for a in answers:
        assert isinstance(a["accepted"], bool)
        assert (a["reason"] is None) == a["accepted"]
        np_ = a["state"]["next_pose"]
        assert np_["words"].startswith("hold the board") and len(np_["outline_px"]) == 4
        assert set(np_["tilt_deg"]) == {"about_x", "about_y"} and np_["distance_m"] > 0
    # from the 3rd view on the session solves: focal length near the sample's reference
    fx = last["cameras"][0]["intrinsics"][0]
    assert abs(fx / REF_FX - 1) < 0.02
    assert finished["session"]["state"] == last


def test_finish_gives_a_job_of_exactly_the_accepted_frames(finished: dict, server: Server) -> None:
    job = finished["job"]
    assert job["status"] == "succeeded", job.get("error")
    accepted = [p for p, a in zip(finished["sent"], finished["answers"], strict=True) if a["accepted"]]
    db = connect_data_dir(server.data_dir)
    rows = db.execute("SELECT name, sha256 FROM job_inputs WHERE job_id = ? ORDER BY idx",
                      (job["id"],)).fetchall()
    db.close()
    assert [r[0] for r in rows] == [p.name for p in accepted]
    assert [r[1] for r in rows] == [hashlib.sha256(p.read_bytes()).hexdigest() for p in accepted]
    cam = job["result"]["cameras"][0]
    assert abs(cam["intrinsics"][0] / REF_FX - 1) < 0.02
    assert len(cam["images_used"]) + len(cam["images_rejected"]) == len(accepted)
    after = finished["after"]
    assert after["status"] == "finished" and after["job_id"] == job["id"]


def test_finished_session_refuses_frames(finished: dict, server: Server, datasets: Path) -> None:
    sid = finished["session"]["id"]
    with server.client() as c:
        assert_error_shape(frame(c, sid, left_images(datasets)[0]), 409, "session_finished")
        assert_error_shape(c.post(f"/api/v1/sessions/{sid}/finish"), 409, "session_finished")
        assert_error_shape(c.delete(f"/api/v1/sessions/{sid}"), 409, "session_finished")


def test_unknown_session_is_404(server: Server, datasets: Path) -> None:
    with server.client() as c:
        assert_error_shape(frame(c, "0" * 32, left_images(datasets)[0]), 404, "not_found")
        assert_error_shape(c.get(f"/api/v1/sessions/{'0' * 32}"), 404, "not_found")


def test_rejections_no_board_and_too_close(server: Server, datasets: Path, tmp_path: Path) -> None:
    import cv2
    import numpy as np

    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    with server.client() as c:
        sid = new_session(c)["id"]
        a = frame(c, sid, blank).json()
        assert a["accepted"] is False and a["reason"] == "no_board" and a["state"]["views"] == 0
        p = left_images(datasets)[0]
        assert frame(c, sid, p).json()["accepted"] is True
        a = frame(c, sid, p).json()  # the same pose again
        assert a["accepted"] is False and a["reason"] == "too_close" and a["state"]["views"] == 1
        assert a["state"]["frames"] == 3 and a["state"]["rejected"] == {"no_board": 1, "too_close": 1}
        # blurred: the same view smoothed well past the session's limit
        img = cv2.imread(str(left_images(datasets)[1]), cv2.IMREAD_GRAYSCALE)
        blurred = tmp_path / "blurred.png"
        cv2.imwrite(str(blurred), cv2.GaussianBlur(img, (0, 0), 2.5))
        r = c.post("/api/v1/sessions", json={"config": CONFIG, "capture": {"max_blur_px": 1.5}})
        sid2 = r.json()["id"]
        a = frame(c, sid2, blurred).json()
        if a["reason"] != "no_board":  # the detector may already give up on it
            assert a["accepted"] is False and a["reason"] == "blurred", a
            assert a["checks"][0]["blur_px"] > 1.5
        a = frame(c, sid2, left_images(datasets)[1]).json()
        assert a["accepted"] is True and a["checks"][0]["blur_px"] < 1.5
        assert c.delete(f"/api/v1/sessions/{sid}").status_code == 204
        assert_error_shape(frame(c, sid, p), 409, "session_abandoned")


def test_bad_frames(server: Server, datasets: Path, tmp_path: Path) -> None:
    import cv2

    left = left_images(datasets)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(left[2])), (320, 240)))
    with server.client() as c:
        sid = new_session(c)["id"]
        assert frame(c, sid, left[0]).status_code == 200
        err = assert_error_shape(frame(c, sid, small), 422, "frame_size_mismatch")
        assert err["detail"]["expected"] == [640, 480] and err["detail"]["size"] == [320, 240]
        # not an image
        r = c.post(f"/api/v1/sessions/{sid}/frames", files=[("image", ("x.jpg", b"not an image", "image/jpeg"))])
        assert_error_shape(r, 422, "invalid_image")
        # two images for a mono session
        r = c.post(f"/api/v1/sessions/{sid}/frames", files=[("image", (p.name, p.read_bytes(), "image/jpeg"))
                                                            for p in left[:2]])
        assert_error_shape(r, 422)
        # nothing stored was lost: the session still holds its one view
        assert c.get(f"/api/v1/sessions/{sid}").json()["state"]["views"] == 1
        # stereo session sent a single image
        st = new_session(c, {**CONFIG, "mode": "stereo"})["id"]
        assert_error_shape(frame(c, st, left[0]), 422, "stereo_needs_pair")
        assert_error_shape(frame(c, st, left[0], field="cam0"), 422, "stereo_needs_pair")
        # bad config
        assert_error_shape(c.post("/api/v1/sessions", json={"config": {"board": "nonsense"}}), 422,
                           "invalid_config")
        assert_error_shape(c.post(f"/api/v1/sessions/{sid}/finish"), 409, "too_few_views")


def test_stereo_pair_accepted(server: Server, datasets: Path) -> None:
    d = datasets / "opencv_samples_stereo_9x6"
    with server.client() as c:
        sid = new_session(c, {**CONFIG, "mode": "stereo"})["id"]
        files = [("cam0", ("left01.jpg", (d / "left01.jpg").read_bytes(), "image/jpeg")),
                 ("cam1", ("right01.jpg", (d / "right01.jpg").read_bytes(), "image/jpeg"))]
        a = c.post(f"/api/v1/sessions/{sid}/frames", files=files).json()
        assert a["accepted"] is True and a["state"]["views"] == 1 and len(a["state"]["cameras"]) == 2


def stereo_frame(c: httpx.Client, sid: str, left: Path, right: Path) -> httpx.Response:
    return c.post(f"/api/v1/sessions/{sid}/frames",
                  files=[("cam0", (left.name, left.read_bytes(), "image/jpeg")),
                         ("cam1", (right.name, right.read_bytes(), "image/jpeg"))])


def test_stereo_session_to_a_stereo_job_of_exactly_the_accepted_pairs(server: Server, datasets: Path,
                                                                     tmp_path: Path) -> None:
    """Real pairs streamed until both cameras are done (a repeated pair is
    refused as too close, a right image of another size is 422); finish
    gives a succeeded stereo job whose inputs are exactly the accepted
    pairs, in order, both cameras."""
    import cv2

    d = datasets / "opencv_samples_stereo_9x6"
    lefts = sorted(d.glob("left*.jpg"))
    pairs = [(p, d / p.name.replace("left", "right")) for p in lefts]
    assert len(pairs) == 13 and all(r.exists() for _, r in pairs)
    small = tmp_path / "right_small.png"
    cv2.imwrite(str(small), cv2.resize(cv2.imread(str(pairs[1][1])), (320, 240)))
    sent, answers = [], []
    with server.client() as c:
        sid = new_session(c, {**CONFIG, "mode": "stereo"})["id"]
        for k, (lp, rp) in enumerate(pairs):
            r = stereo_frame(c, sid, lp, rp)
            assert r.status_code == 200, r.text
            answers.append(r.json())
            sent.append((lp, rp))
            if k == 0:  # the same pair again: refused, nothing held changes
                a = stereo_frame(c, sid, lp, rp).json()
                assert a["accepted"] is False and a["reason"] == "too_close" and a["state"]["views"] == 1
                answers.append(a)
                sent.append((lp, rp))
                err = assert_error_shape(stereo_frame(c, sid, pairs[1][0], small), 422, "frame_size_mismatch")
                assert err["detail"]["camera"] == 1 and err["detail"]["size"] == [320, 240]
            if answers[-1]["state"]["done"]:
                break
        last = answers[-1]["state"]
        assert last["done"] is True, last
        assert all(cam["passed"] for cam in last["cameras"]) and len(last["cameras"]) == 2
        accepted = [p for p, a in zip(sent, answers, strict=True) if a["accepted"]]
        assert 3 <= len(accepted) == last["views"] and all(cam["views"] == len(accepted) for cam in last["cameras"])
        assert len(accepted) < len(sent)  # at least the repeated pair was refused
        for cam in last["cameras"]:
            assert abs(cam["intrinsics"][0] / REF_FX - 1) < 0.03  # both cameras of this rig: fx ~ 536 px
        r = c.post(f"/api/v1/sessions/{sid}/finish")
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["job_id"], timeout=300)
    assert job["status"] == "succeeded", job.get("error")
    assert job["mode"] == "stereo" and job["images"] == [len(accepted), len(accepted)]
    assert len(job["result"]["cameras"]) == 2 and 0.07 < job["result"]["stereo"]["baseline_m"] < 0.10
    db = connect_data_dir(server.data_dir)
    rows = db.execute("SELECT camera, idx, name, sha256 FROM job_inputs WHERE job_id = ? ORDER BY camera, idx",
                      (job["id"],)).fetchall()
    db.close()
    for cam in (0, 1):
        mine = [r for r in rows if r[0] == cam]
        assert [r[1] for r in mine] == list(range(len(accepted)))
        assert [r[2] for r in mine] == [p[cam].name for p in accepted]
        assert [r[3] for r in mine] == [hashlib.sha256(p[cam].read_bytes()).hexdigest() for p in accepted]


@pytest.fixture(scope="module")
def tight_server(tmp_path_factory: pytest.TempPathFactory) -> Server:
    from tests.service.conftest import start_server, stop_server

    srv = start_server(tmp_path_factory.mktemp("calsvc-tight") / "data", workers=0,
                       env_extra={"CALSVC_SESSION_IDLE_SECONDS": "3", "CALSVC_SESSION_MAX_FRAMES": "2",
                                  # the sample frames are 25-30 kB
                                  "CALSVC_MAX_FILE_BYTES": "65536"})
    yield srv
    stop_server(srv)


def test_frame_limit_and_expiry(tight_server: Server, datasets: Path, tmp_path: Path) -> None:
    import time

    import cv2
    import numpy as np

    left = left_images(datasets)
    rng = np.random.default_rng(0)
    big = tmp_path / "big.png"  # noise does not compress: ~82 kB
    cv2.imwrite(str(big), rng.integers(0, 256, (256, 320), np.uint8))
    huge = tmp_path / "huge.png"  # ~300 kB: past the whole request's limit (2 files + 64 kB)
    cv2.imwrite(str(huge), rng.integers(0, 256, (480, 640), np.uint8))
    assert 65536 < big.stat().st_size < 2 * 65536 + 65536 < huge.stat().st_size
    with tight_server.client() as c:
        sid = new_session(c)["id"]
        err = assert_error_shape(frame(c, sid, big), 413, "file_too_large")
        assert err["detail"]["max_file_bytes"] == 65536
        assert_error_shape(frame(c, sid, huge), 413, "payload_too_large")
        assert c.get(f"/api/v1/sessions/{sid}").json()["frames"] == 0  # a refused upload is no frame
        assert frame(c, sid, left[0]).status_code == 200
        assert frame(c, sid, left[1]).status_code == 200
        err = assert_error_shape(frame(c, sid, left[2]), 429, "too_many_frames")
        assert err["detail"]["max_frames"] == 2
        sid2 = new_session(c)["id"]
        assert frame(c, sid2, left[0]).json()["accepted"] is True
        time.sleep(4)
        assert_error_shape(frame(c, sid2, left[1]), 409, "session_expired")
        s = c.get(f"/api/v1/sessions/{sid2}").json()
        assert s["status"] == "expired" and s["expires_at"] is None
    db = connect_data_dir(tight_server.data_dir)
    n = db.execute("SELECT count(*) FROM capture_frames WHERE session_id = ?", (sid2,)).fetchone()[0]
    db.close()
    assert n == 0  # an expired session keeps no frames


@pytest.mark.browser
def test_operator_page_in_headless_chromium(server: Server, datasets: Path, artifacts_dir: Path) -> None:
    """The operator page loads nothing but itself and the session API, and
    shows the session's live state: views, the next pose outline, the gates."""
    from tests.report.chromium_cdp import chromium_binary, inspect_page

    if chromium_binary() is None:
        pytest.fail("headless Chromium is needed: apt-get install -y chromium")
    with server.client() as c:
        # a gate 4 views cannot meet: the page must still be asking for the next pose
        sid = new_session(c, {**CONFIG, "gates": {"mpe_px": 0.01}})["id"]
        for p in left_images(datasets)[:4]:
            assert frame(c, sid, p).json()["accepted"] is True
        state = c.get(f"/api/v1/sessions/{sid}").json()["state"]
    url = f"{server.url}/capture#session={sid}&token={server.token}"
    probe = ("({views: document.getElementById('views').textContent,"
             " words: document.getElementById('words').textContent,"
             " points: document.getElementById('pose').getAttribute('points'),"
             " cells: document.querySelectorAll('#cells rect').length,"
             " filled: Array.from(document.querySelectorAll('#cells rect'))"
             "   .filter(r => r.getAttribute('fill') !== 'none').length,"
             " gates: Array.from(document.querySelectorAll('#gates tr')).map(t => t.className),"
             " done: getComputedStyle(document.getElementById('done')).display})")
    seen = inspect_page(url, wait_for="document.body.dataset.version", probe=probe)
    (artifacts_dir / "capture-operator-page.png").write_bytes(seen.screenshot_png)
    assert seen.console_errors == []
    assert all(u.startswith(server.url) for u in seen.requests), seen.requests
    assert {u.split("?")[0] for u in seen.requests} == {f"{server.url}/capture", f"{server.url}/api/v1/sessions/{sid}"}
    got = seen.probe
    assert got["views"] == "4" and got["words"] == state["next_pose"]["words"]
    pts = [tuple(float(x) for x in p.split(",")) for p in got["points"].split()]
    want = state["next_pose"]["outline_px"]
    assert len(pts) == 4 and all(abs(a - b) < 0.06 for p, q in zip(pts, want, strict=True) for a, b in zip(p, q, strict=True))
    counts = state["cameras"][0]["coverage_counts"]
    assert got["cells"] == 100 and got["filled"] == sum(v > 0 for row in counts for v in row) > 10
    assert got["gates"] == ["pass" if g["pass"] else "fail" for g in state["verdict"]["gates"]]
    assert got["done"] == "none"  # the session has not passed yet


def test_session_from_a_profile(server: Server) -> None:
    with server.client() as c:
        r = c.post("/api/v1/profiles", json={"name": "capture-line", "config": CONFIG})
        assert r.status_code in (200, 201), r.text
        r = c.post("/api/v1/sessions", json={"profile": "capture-line"})
        assert r.status_code == 201, r.text
        s = r.json()
        assert s["config"]["lensmodel"] == "LENSMODEL_OPENCV4" and s["config"]["gates"] == CONFIG["gates"]
        assert str(s["config"].get("profile", "")).startswith("capture-line")
        assert_error_shape(c.post("/api/v1/sessions", json={"profile": "no-such-profile", "config": {"board": BOARD}}),
                           422, "unknown_profile")

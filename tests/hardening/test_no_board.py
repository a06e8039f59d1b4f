"""No board found in any image of a camera (docs/hardening.md): the job
fails with `no_board_found`, its message names the board and says why, and
its detail lists every image with its reason (stereo: per camera, per file);
the same through `calsvc calibrate`. Real images with a board string that
does not match them (the 9x6 chessboard described as 12x10) and board-less
images of the right size."""
from __future__ import annotations

import subprocess
from pathlib import Path

import cv2
import numpy as np

from tests.hardening.conftest import CALSVC, Server, image_files, left_images, submit, wait_done

WRONG_BOARD = "chessboard:12x10:0.025"


def _rights(datasets: Path, n: int) -> list[Path]:
    return sorted((datasets / "opencv_samples_stereo_9x6").glob("right*.jpg"))[:n]


def blank_pngs(n: int, prefix: str = "blank") -> list[tuple[str, bytes]]:
    """Board-less 640x480 grey images (the corpus's "valid image, no board")."""
    data = cv2.imencode(".png", np.full((480, 640), 128, np.uint8))[1].tobytes()
    return [(f"{prefix}{i:02d}.png", data) for i in range(n)]


def _failed(server: Server, files: list, config: dict) -> dict:
    with server.client("a") as c:
        r = submit(c, files, config)
        assert r.status_code == 202, r.text
        job = wait_done(c, r.json()["id"])
    assert job["status"] == "failed" and job["result"] is None, job
    return job["error"]


def test_mono_wrong_board_says_no_board_found(keyed_server: Server, datasets) -> None:
    imgs = left_images(datasets, 3)
    err = _failed(keyed_server, image_files(imgs), {"board": WRONG_BOARD})
    assert err["code"] == "no_board_found", err
    assert WRONG_BOARD in err["message"] and "3 image(s)" in err["message"], err
    assert "imagersize" not in err["message"]
    assert err["detail"]["rejected"] == [{"image": p.name, "reason": "board not detected"} for p in imgs]
    assert err["detail"]["cameras"] == [{"camera": 0, "images": 3, "usable": 0}]


def test_stereo_wrong_board_lists_both_cameras(keyed_server: Server, datasets) -> None:
    left, right = left_images(datasets, 3), _rights(datasets, 3)
    err = _failed(keyed_server, image_files(left, "cam0") + image_files(right, "cam1"),
                  {"board": WRONG_BOARD, "mode": "stereo"})
    assert err["code"] == "no_board_found", err
    assert "camera 0's 3 image(s) and camera 1's 3 image(s)" in err["message"], err
    expected = [{"camera": cam, "image": p.name, "reason": "board not detected"}
                for cam, paths in ((0, left), (1, right)) for p in paths]
    assert err["detail"]["rejected"] == expected


def test_stereo_one_camera_without_board(keyed_server: Server, datasets) -> None:
    """cam0 sees the board in every image, cam1 in none: the error names
    camera 1, and the detail still gives both cameras' counts."""
    left = left_images(datasets, 3)
    blanks = blank_pngs(3, "right")
    files = image_files(left, "cam0") + [("cam1", (n, d, "image/png")) for n, d in blanks]
    err = _failed(keyed_server, files, {"board": "chessboard:9x6:0.025", "mode": "stereo", "pairing": "order"})
    assert err["code"] == "no_board_found", err
    assert "camera 1's 3 image(s)" in err["message"] and "camera 0" not in err["message"], err
    assert err["detail"]["rejected"] == [{"camera": 1, "image": n, "reason": "board not detected"} for n, _ in blanks]
    assert err["detail"]["cameras"] == [{"camera": 0, "images": 3, "usable": 3},
                                        {"camera": 1, "images": 3, "usable": 0}]


def _cli(tmp_path: Path, *args: str):
    return subprocess.run([str(CALSVC), "calibrate", "--board", WRONG_BOARD, "--json", *args],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)


def test_cli_mono_wrong_board(tmp_path: Path, datasets) -> None:
    imgs = left_images(datasets, 3)
    r = _cli(tmp_path, *map(str, imgs))
    assert r.returncode == 1 and r.stdout == "", r.stderr
    assert f"error: no_board_found: no board {WRONG_BOARD} found" in r.stderr, r.stderr
    for p in imgs:
        assert f"  {p.name}: board not detected" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "imagersize" not in r.stderr


def test_cli_stereo_wrong_board(tmp_path: Path, datasets) -> None:
    left, right = left_images(datasets, 3), _rights(datasets, 3)
    r = _cli(tmp_path, "--cam0", *map(str, left), "--cam1", *map(str, right))
    assert r.returncode == 1 and r.stdout == "", r.stderr
    assert "error: no_board_found:" in r.stderr, r.stderr
    for cam, paths in ((0, left), (1, right)):
        for p in paths:
            assert f"  camera {cam} {p.name}: board not detected" in r.stderr, r.stderr

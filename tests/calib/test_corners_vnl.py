"""corners.vnl: round trip, format, and mrcal's own tools reading our file."""
from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import mrcal
import numpy as np
import pytest

from calib.boards import parse_board
from calib.detect import detect_images
from calib.io.corners_vnl import CornersFileError, read_corners_vnl, write_corners_vnl
from calib.mono.mrcal_solve import calibrate_mrcal
from calib.types import ImageInput, ViewObservation

BOARD = parse_board("chessboard:4x3:0.02")


def _views() -> list[ViewObservation]:
    rng = np.random.default_rng(0)
    a = rng.uniform(10, 600, (12, 2))
    b = rng.uniform(10, 600, (12, 2))
    b[[1, 7]] = np.nan
    return [
        ViewObservation("a.png", (640, 480), a),
        ViewObservation("b.png", (640, 480), b),
        ViewObservation("c.png", (640, 480), None, "board not detected"),
    ]


def test_format_lines() -> None:
    text = write_corners_vnl(_views(), BOARD)
    lines = text.splitlines()
    assert lines[0] == "# filename x y level"
    assert len(lines) == 1 + 12 + 12 + 1
    assert lines[1].startswith("a.png ") and lines[1].endswith(" 0")
    assert lines[1 + 12 + 1] == "b.png - - -"  # unseen corner 1 of b
    assert lines[-1] == "c.png - - -"


def test_round_trip_is_exact(tmp_path: Path) -> None:
    views = _views()
    write_corners_vnl(views, BOARD, tmp_path / "corners.vnl")
    back = read_corners_vnl(tmp_path / "corners.vnl", BOARD, (640, 480))
    assert [v.name for v in back] == ["a.png", "b.png", "c.png"]
    np.testing.assert_array_equal(back[0].corners, views[0].corners)
    np.testing.assert_array_equal(back[1].corners, views[1].corners)  # NaN rows kept
    assert back[2].reason == "board not detected" and back[2].corners is None
    assert all(v.imagersize == (640, 480) for v in back)
    # text and stream sources read the same
    text = (tmp_path / "corners.vnl").read_text()
    assert len(read_corners_vnl(io.StringIO(text), BOARD)) == 3
    assert len(read_corners_vnl(text, BOARD)) == 3


def test_whitespace_in_names_and_bad_files() -> None:
    v = [ViewObservation("my image.png", (640, 480), np.full((12, 2), 5.0))]
    text = write_corners_vnl(v, BOARD)
    assert text.splitlines()[1].startswith("my%20image.png ")
    assert read_corners_vnl(text, BOARD)[0].name == "my image.png"
    with pytest.raises(CornersFileError, match="has 2 corner rows"):
        read_corners_vnl("# filename x y level\na.png 1 2 0\na.png 3 4 0\n", BOARD)
    with pytest.raises(CornersFileError, match="line 2"):
        read_corners_vnl("# filename x y level\na.png 1 2 0 9 9\n", BOARD)
    # weights: '-' and <= 0 mean not seen; levels: < 0 means not seen
    rows = "".join(f"a.png {i + 1} {i + 1} {'-1' if i == 0 else '0'}\n" for i in range(12))
    got = read_corners_vnl(rows, BOARD)[0]
    assert np.isnan(got.corners[0, 0]) and got.corners[1, 0] == 2
    rows = "".join(f"a.png {i + 1} {i + 1} {'0' if i == 1 else '0.5'}\n" for i in range(12))
    got = read_corners_vnl(rows, BOARD, weight_column="weight")[0]
    assert np.isnan(got.corners[1, 0]) and got.corners[0, 0] == 1  # weight 0 = not seen


@pytest.fixture(scope="module")
def left_views(datasets: Path) -> list[ViewObservation]:
    files = sorted((datasets / "opencv_samples_stereo_9x6").glob("left*.jpg"))
    return detect_images([ImageInput(f.name, f.read_bytes()) for f in files], parse_board("chessboard:9x6:0.025"))


def test_mrcal_reads_our_file(tmp_path: Path, left_views: list[ViewObservation]) -> None:
    board = parse_board("chessboard:9x6:0.025")
    path = tmp_path / "corners.vnl"
    write_corners_vnl(left_views, board, path)
    obs, ifc, paths = mrcal.compute_chessboard_corners(9, 6, corners_cache_vnl=str(path), weight_column_kind="level")
    assert len(obs) == len(left_views) == 13
    for o, v in zip(obs, left_views, strict=False):
        np.testing.assert_allclose(o[..., :2].reshape(-1, 2), v.corners, rtol=0, atol=1e-12)
        assert np.all(o[..., 2] == 1.0)


@pytest.mark.slow
def test_mrcal_calibrate_cameras_on_our_corners_matches_ours(tmp_path: Path, left_views: list[ViewObservation]) -> None:
    """Our mrcal backend and mrcal-calibrate-cameras --corners-cache, same
    corners, lens model, board and focal seed: same intrinsics (measured
    3e-10 relative)."""
    board = parse_board("chessboard:9x6:0.025")
    write_corners_vnl(left_views, board, tmp_path / "corners.vnl")
    focal = 550.0
    tool = Path(sys.executable).parent / "mrcal-calibrate-cameras"
    cmd = [str(tool), "--corners-cache", "corners.vnl", "--lensmodel", "LENSMODEL_OPENCV8",
           "--focal", str(focal), "--object-spacing", "0.025", "--object-width-n", "9",
           "--object-height-n", "6", "--imagersize", "640", "480", "--outdir", str(tmp_path), "*"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    theirs = mrcal.cameramodel(str(tmp_path / "camera-0.cameramodel"))
    ours = calibrate_mrcal(left_views, board, "LENSMODEL_OPENCV8", (640, 480), focal_estimate_px=focal)
    a, b = theirs.intrinsics()[1], ours.intrinsics
    assert theirs.intrinsics()[0] == ours.lensmodel
    np.testing.assert_allclose(b[:4], a[:4], rtol=1e-6)
    np.testing.assert_allclose(b[4:], a[4:], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(ours.extra["calobject_warp_m"], theirs.optimization_inputs()["calobject_warp"],
                               rtol=1e-5, atol=1e-10)


def test_unusual_names_round_trip() -> None:
    """Names that were comments (#00.jpg), merged (a b / a_b) or not ASCII
    come back exactly, as separate views with all their corners."""
    names = ["#00.jpg", "a b.jpg", "a_b.jpg", "100%.jpg", "caméra 1.png", "tab\there.png", "%2300.jpg"]
    views = [ViewObservation(n, (640, 480), np.full((12, 2), float(i + 1))) for i, n in enumerate(names)]
    text = write_corners_vnl(views, BOARD)
    assert text.isascii() and all(not line.startswith("#") for line in text.splitlines()[1:])
    back = read_corners_vnl(text, BOARD, (640, 480))
    assert [v.name for v in back] == names
    for i, v in enumerate(back):
        np.testing.assert_array_equal(v.corners, np.full((12, 2), float(i + 1)))
    assert write_corners_vnl(back, BOARD) == text  # re-submitting our own file gives the same file

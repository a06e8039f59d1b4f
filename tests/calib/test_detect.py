"""Corner detection: accuracy on rendered known truth, the classic detector
finding what SB misses on real images, the SB fallback, canonical order, large-image fast path, and
per-image rejection reasons."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.boards import parse_board
from calib.detect import (
    NOT_DETECTED,
    SYM_ALT_ITERS,
    SYM_ALT_SIGMA_FRAC,
    canonical_order,
    detect_images,
    detect_view,
    find_chessboard,
    find_classic,
    refine_symmetric,
)
from calib.errors import ImageError
from calib.io.images import decode_gray
from calib.testing.synthetic import render_views, truth_model
from calib.types import ImageInput

BOARD = parse_board("chessboard:9x6:0.03")


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


@pytest.fixture(scope="module")
def rendered() -> tuple[list[tuple[str, np.ndarray]], np.ndarray]:
    model = truth_model("LENSMODEL_OPENCV8", (960, 720))
    images, truth, _ = render_views(model, BOARD, 4, seed=2)
    return images, truth


def test_rendered_corners_match_truth(rendered) -> None:
    images, truth = rendered
    for (name, img), q in zip(images, truth, strict=False):
        v = detect_view(name, img, BOARD)
        assert v.usable and v.detector == "classic"
        # classic + point-symmetry refinement on these renders: 0.010-0.018 px
        # (SB+ACCURACY: 0.024-0.030 px, classic + cornerSubPix 0.031-0.041 px)
        assert _rms(v.corners, q) < 0.03, name


def test_classic_fallback_on_rendered(rendered) -> None:
    images, truth = rendered
    c = find_classic(images[0][1], BOARD)
    assert c is not None
    assert _rms(canonical_order(c, BOARD), truth[0]) < 0.1


def test_large_image_fast_path_accuracy() -> None:
    model = truth_model("LENSMODEL_OPENCV8", (2400, 1800))
    images, truth, _ = render_views(model, BOARD, 1, seed=5)
    corners, detector = find_chessboard(images[0][1], BOARD)
    assert detector == "classic@1/4"  # searched at 600 px
    assert _rms(corners, truth[0]) < 0.06


def test_canonical_order_undoes_symmetries(rendered) -> None:
    _, truth = rendered
    q = truth[0]  # canonical by construction
    g = q.reshape(BOARD.rows, BOARD.cols, 2)
    for perm in (g[::-1, ::-1], g[:, ::-1], g[::-1, :]):  # 180 deg, two mirrors
        np.testing.assert_array_equal(canonical_order(perm.reshape(-1, 2), BOARD), q)
    sq = parse_board("chessboard:6x6:0.03")
    s = q.reshape(BOARD.rows, BOARD.cols, 2)[:, :6]  # a 6x6 grid, canonical
    for k in (1, 2, 3):
        for m in (lambda a: a, lambda a: a.transpose(1, 0, 2)):
            got = canonical_order(m(np.rot90(s, k)).reshape(-1, 2), sq)
            np.testing.assert_array_equal(got, s.reshape(-1, 2))


def _axes(c: np.ndarray, board) -> tuple[np.ndarray, np.ndarray]:
    g = c.reshape(board.rows, board.cols, 2)
    return (g[:, -1] - g[:, 0]).mean(0), (g[-1] - g[0]).mean(0)


def test_real_views_share_one_orientation(datasets: Path) -> None:
    """boofcv 4x6 is even x even (180-degree symmetric): every view's +x axis
    points right in the image and the grid is clockwise (not mirrored)."""
    board = parse_board("chessboard:4x6:0.03")
    files = sorted((datasets / "boofcv_sony_dsc_hx5v_chessboard_4x6").glob("frame*.jpg"))
    views = detect_images([ImageInput(f.name, f.read_bytes()) for f in files], board)
    assert all(v.usable for v in views)
    for v in views:
        u, w = _axes(v.corners, board)
        assert u[0] > 0, v.name
        assert u[0] * w[1] - u[1] * w[0] > 0, v.name


@pytest.mark.slow
def test_classic_finds_what_sb_misses(datasets: Path) -> None:
    """photonvision_gloworm: SB (EXHAUSTIVE|ACCURACY) finds 5/25, SB
    (ACCURACY) 15/25, the classic detector (tried first) 25/25. img1..img18
    (10 files in name order) hold 5 that only the classic detector finds."""
    board = parse_board("chessboard:8x6:0.0254")
    files = sorted((datasets / "photonvision_gloworm_chessboard_8x6" / "960_720_1").glob("*.jpg"))[:10]
    views = detect_images([ImageInput(f.name, f.read_bytes()) for f in files], board)
    assert all(v.usable for v in views), [v.name for v in views if not v.usable]
    assert all(v.detector == "classic" for v in views)


def test_sb_finds_what_classic_misses(datasets: Path) -> None:
    """sourishg_stereo_webcam_9x6/2/right27.jpg (270x180): the classic
    detector misses the board, SB (ACCURACY) finds it."""
    board = parse_board("chessboard:9x6:0.02423")
    f = datasets / "sourishg_stereo_webcam_9x6" / "2" / "right27.jpg"
    gray = decode_gray(f.read_bytes(), f.name)
    assert find_classic(gray, board) is None
    v = detect_view(f.name, gray, board)
    assert v.usable and v.detector == "sb"


def test_reduced_sb_fallback_on_real_images(datasets: Path, monkeypatch) -> None:
    """udacity_gopro_wide_8x6 (1280x960): the SB fallback of an image the
    classic detector misses runs on the copy reduced to 640x480 only (SB at
    native resolution costs ~0.5-2.5 s per image without a board). It finds
    the board of GOPR0032.jpg at the corners the classic path gives (refined
    at full resolution), and rejects GOPR0055.jpg, which holds none."""
    import calib.detect as det

    board = parse_board("chessboard:8x6:0.025")
    folder = datasets / "udacity_gopro_wide_8x6"
    gray = decode_gray((folder / "GOPR0032.jpg").read_bytes(), "GOPR0032.jpg")
    expected, name = find_chessboard(gray, board)
    assert name == "classic"
    got, name = det._find_sb_reduced(gray, board, 2)
    assert name == "sb@1/2" and got is not None
    d = np.linalg.norm(got - expected, axis=1)
    assert np.median(d) < 0.01 and d.max() < 0.2  # SB's copy corners start up to ~2 px off

    sizes: list[tuple[int, int]] = []
    real_find_sb = det.find_sb
    monkeypatch.setattr(det, "find_sb", lambda g, b, flags=det._SB_FLAGS: sizes.append(g.shape) or real_find_sb(g, b, flags))
    empty = decode_gray((folder / "GOPR0055.jpg").read_bytes(), "GOPR0055.jpg")
    assert find_chessboard(empty, board) == (None, None)
    assert sizes and all(s == (480, 640) for s in sizes)


def test_refine_symmetric_recovers_perturbed_corners(rendered) -> None:
    """Started up to 1.5 px off, the point-symmetry refinement returns to
    the true corners (0.010-0.018 px RMS on these renders)."""
    images, truth = rendered
    rng = np.random.default_rng(0)
    img, q = images[1][1], truth[1]
    start = q + rng.uniform(-1.5, 1.5, q.shape)
    got = refine_symmetric(img, start, BOARD)
    assert _rms(got, q) < 0.03
    assert np.abs(got - q).max() < 0.1


def test_refine_symmetric_keeps_each_corners_lower_variance_smoothing(rendered) -> None:
    """Each corner is the refinement with SYM_SIGMA_FRAC's smoothing or
    SYM_ALT_ITERS steps from it with SYM_ALT_SIGMA_FRAC's (filtered
    differently: within 0.02 px), whichever has the smaller variance
    estimate; on this render some corners take each, and the choice is
    closer to the truth than the first (0.0138 vs 0.0170 px RMS)."""
    images, truth = rendered
    img, q = images[3][1], truth[3]
    start = q + np.random.default_rng(1).uniform(-1.0, 1.0, q.shape)
    got = refine_symmetric(img, start, BOARD)
    first = refine_symmetric(img, start, BOARD, alt_sigma_frac=None)
    alt = refine_symmetric(img, first, BOARD, sigma_frac=SYM_ALT_SIGMA_FRAC, iters=SYM_ALT_ITERS, alt_sigma_frac=None)
    d_first = np.linalg.norm(got - first, axis=1)
    assert np.minimum(d_first, np.linalg.norm(got - alt, axis=1)).max() < 0.02
    assert (d_first == 0).any() and (d_first > 0).any()
    assert _rms(got, q) < _rms(first, q) < 0.03


def test_detect_images_reasons_and_order(rendered) -> None:
    images, _ = rendered
    small = cv2.resize(images[1][1], (480, 360))
    blank = np.full((720, 960), 128, np.uint8)
    inputs = [
        ImageInput("a.png", _png(images[0][1])),
        ImageInput("small.png", _png(small)),
        ImageInput("notes.txt", b"these are not the pixels you are looking for\n"),
        ImageInput("blank.png", _png(blank)),
        ImageInput("trunc.jpg", cv2.imencode(".jpg", images[2][1])[1].tobytes()[:5000]),
        ImageInput("b.png", pixels=images[3][1]),
    ]
    calls: list[tuple[str, int, int]] = []
    views = detect_images(inputs, BOARD, progress=lambda s, d, t: calls.append((s, d, t)), workers=2)
    assert [v.name for v in views] == [i.name for i in inputs]
    r = {v.name: v.reason for v in views}
    assert r["a.png"] is None and r["b.png"] is None
    assert r["small.png"] == "wrong image size 480x360, expected 960x720"
    assert r["notes.txt"].startswith("unreadable image: not an image")
    assert r["trunc.jpg"].startswith("unreadable image: corrupt JPEG")
    assert r["blank.png"] == NOT_DETECTED
    assert calls[0] == ("detect", 0, 6) and calls[-1] == ("detect", 6, 6)
    assert [d for _, d, _ in calls] == sorted(d for _, d, _ in calls)


def test_imageio_errors() -> None:
    with pytest.raises(ImageError, match="empty"):
        decode_gray(b"", "e.png")
    with pytest.raises(ImageError, match="not an image"):
        decode_gray(b"%PDF-1.4 ...", "x.pdf")
    with pytest.raises(ImageError, match="16-bit"):
        decode_gray(_png(np.zeros((64, 64), np.uint16)), "deep.png")
    with pytest.raises(ImageError, match="too small"):
        decode_gray(_png(np.zeros((8, 8), np.uint8)), "tiny.png")
    png = _png(np.zeros((64, 64, 3), np.uint8))
    with pytest.raises(ImageError, match="corrupt"):
        decode_gray(png[:60], "cut.png")
    g = decode_gray(_png(np.full((40, 50, 3), (10, 20, 30), np.uint8)), "c.png")
    assert g.shape == (40, 50) and g.dtype == np.uint8


def _rolled_pose(board, roll_deg: float, distance_m: float, tilt_deg: float = 15.0) -> np.ndarray:
    """rt_cam_board with the board centre on the optical axis, rolled about
    it by roll_deg (and tilted a little about x)."""
    import mrcal

    r = mrcal.r_from_R(mrcal.R_from_r(np.array([0, 0, np.radians(roll_deg)]))
                       @ mrcal.R_from_r(np.array([np.radians(tilt_deg), 0, 0])))
    centre = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0])
    t = np.array([0, 0, distance_m]) - mrcal.R_from_r(r) @ centre
    return np.concatenate((r, t))


@pytest.mark.parametrize("spec,rolls", [
    ("chessboard:9x6:0.03", (-80, -40, 0, 40, 80)),   # 180-degree symmetric: any roll < 90
    ("chessboard:6x6:0.03", (-40, 0, 40)),            # 90-degree symmetric: any roll < 45
])
def test_detected_order_follows_the_physical_board(spec: str, rolls: tuple[int, ...]) -> None:
    """Rendered at rolls inside the unambiguous range, the detected corner 0
    is the physical corner 0 (detections match the truth labels)."""
    from calib.testing.synthetic import render_view

    board = parse_board(spec)
    model = truth_model("LENSMODEL_OPENCV5", (800, 600))
    for roll in rolls:
        img, q = render_view(model, board, _rolled_pose(board, roll, 0.9), seed=roll + 100)
        v = detect_view(f"roll{roll}", img, board)
        assert v.usable, roll
        # a wrong order would be off by >= one square (~22 px here); the
        # accuracy proper is tested above (axis-aligned edges: ~0.11 px)
        assert _rms(v.corners, q) < 0.3, roll


def test_corner_cache_key_holds_the_detector_version(rendered, tmp_path, monkeypatch) -> None:
    """A new DETECTOR_VERSION never reads corners cached by an older detector."""
    import calib.testing.datasets as ds

    monkeypatch.setenv("CALSVC_CACHE", str(tmp_path))
    images = rendered[0][:1]
    first = ds.detect_cached(images, BOARD)
    assert len(list(tmp_path.glob("*.pkl"))) == 1
    assert ds.detect_cached(images, BOARD)[0].corners.tolist() == first[0].corners.tolist()  # a cache hit
    assert len(list(tmp_path.glob("*.pkl"))) == 1
    monkeypatch.setattr(ds, "DETECTOR_VERSION", ds.DETECTOR_VERSION + "-next")
    ds.detect_cached(images, BOARD)
    assert len(list(tmp_path.glob("*.pkl"))) == 2

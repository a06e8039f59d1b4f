"""Corner detectors on every real set and on degraded renders (used by
bench/bench_detect.py --real; see its docstring).

Variants per chessboard set, all on one thread (cv2.setNumThreads(1)), the
same images, in the same run:

- ours: calib.detect.find_chessboard (at native resolution: classic locate,
  point-symmetry refinement, SB when the classic detector misses);
- ours before (detector v4): at native resolution classic + point-symmetry
  refinement, then SB ACCURACY, then SB EXHAUSTIVE | ACCURACY at native
  resolution; large images as ours; reported but not one of the baselines;
- classic + cornerSubPix: findChessboardCorners (ADAPTIVE_THRESH |
  NORMALIZE_IMAGE) + cornerSubPix 11x11 half-window (OpenCV's tutorial);
- SB: findChessboardCornersSB, no flags;
- SB + ACCURACY;
- classic + measured refinement (experimental, not shipped: see
  :func:`refine_corners`), reported but not one of the baselines.

ChArUco sets: ours (calib.charuco.detect_charuco) and OpenCV's
CharucoDetector with default parameters. Each variant's corners are
calibrated with mrcal (calib.mono.solve_mono, LENSMODEL_OPENCV8, the
``calsvc calibrate`` default) and the RMS reported.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from calib.boards import BoardSpec, parse_board
from calib.detect import (
    _REDUCED_SB_FLAGS,
    _SB_LAST_RESORT_FLAGS,
    _SUBPIX_CRITERIA,
    NATIVE_MAX_SIDE_PX,
    RETRY_SIDES_PX,
    SEARCH_MAX_SIDE_PX,
    _find_reduced,
    _min_corner_spacing,
    canonical_order,
    find_chessboard,
    find_classic,
    find_sb,
    refine_symmetric,
)
from calib.types import ViewObservation

LENSMODEL = "LENSMODEL_OPENCV8"
# (name, folder under the datasets root, glob, board)
REAL_SETS: list[tuple[str, str, str, str]] = [
    ("opencv_left", "opencv_samples_stereo_9x6", "left*.jpg", "chessboard:9x6:0.025"),
    ("opencv_right", "opencv_samples_stereo_9x6", "right*.jpg", "chessboard:9x6:0.025"),
    ("sony", "boofcv_sony_dsc_hx5v_chessboard_4x6", "*.jpg", "chessboard:4x6:0.03"),
    ("boofcv_fisheye", "boofcv_fisheye_chessboard_4x6", "*.jpg", "chessboard:4x6:0.03"),
    ("picam320", "photonvision_picam_chessboard_7x7/320_240_1", "*.*", "chessboard:7x7:0.0254"),
    ("picam640", "photonvision_picam_chessboard_7x7/640_480_1", "*.*", "chessboard:7x7:0.0254"),
    ("picam960", "photonvision_picam_chessboard_7x7/960_720_1", "*.*", "chessboard:7x7:0.0254"),
    ("picam1920", "photonvision_picam_chessboard_7x7/1920_1080_1", "*.*", "chessboard:7x7:0.0254"),
    ("lifecam480", "photonvision_lifecam_chessboard_10x10/2024-01-02_lifecam_480", "*.*", "chessboard:10x10:0.0254"),
    ("lifecam1280", "photonvision_lifecam_chessboard_10x10/2024-01-02_lifecam_1280", "*.*",
     "chessboard:10x10:0.0254"),
    ("gloworm", "photonvision_gloworm_chessboard_8x6/960_720_1", "*.*", "chessboard:8x6:0.0254"),
    ("udacity", "udacity_gopro_wide_8x6", "*.jpg", "chessboard:8x6:0.025"),
    ("xinningshen", "xinningshen_fisheye_9x6", "*.jpg", "chessboard:9x6:0.025"),
    ("sourishg1_left", "sourishg_stereo_webcam_9x6/1", "left*.jpg", "chessboard:9x6:0.02423"),
    ("sourishg1_right", "sourishg_stereo_webcam_9x6/1", "right*.jpg", "chessboard:9x6:0.02423"),
    ("sourishg2_left", "sourishg_stereo_webcam_9x6/2", "left*.jpg", "chessboard:9x6:0.02423"),
    ("sourishg2_right", "sourishg_stereo_webcam_9x6/2", "right*.jpg", "chessboard:9x6:0.02423"),
    ("charuco_tutorial", "opencv_charuco_tutorial_5x7", "img_*.jpg", "charuco:5x7:0.04:0.02:DICT_6X6_250"),
    ("lifecam_charuco1280", "photonvision_lifecam_charuco_8x8/2024-05-07_lifecam_1280", "*.*",
     "charuco:8x8:0.0254:0.01905:DICT_4X4_1000"),
    ("lifecam_charuco480", "photonvision_lifecam_charuco_8x8/2024-05-07_lifecam_480", "*.*",
     "charuco:8x8:0.0254:0.01905:DICT_4X4_1000"),
    ("lifecam_charuco1280_legacy", "photonvision_lifecam_charuco_8x8/2024-06-19_lifecam_1280_Old_Pattern", "*.*",
     "charuco:8x8:0.0254:0.01905:DICT_4X4_1000:legacy"),
    ("lifecam_charuco480_legacy", "photonvision_lifecam_charuco_8x8/2024-06-19_lifecam_480_Old_Pattern", "*.*",
     "charuco:8x8:0.0254:0.01905:DICT_4X4_1000:legacy"),
]
_EXT = {".jpg", ".jpeg", ".png", ".bmp"}
_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_CRIT = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
EXPERIMENTAL = "classic+measured (experimental)"
BEFORE = "ours before (v4)"
# variants that are not OpenCV baselines
NOT_BASELINES = ("ours", BEFORE, EXPERIMENTAL)

Detector = Callable[[np.ndarray], "np.ndarray | None"]

# ------------------------------------------------ experimental: measured refinement
# Classic locate, then each of REFINERS (cornerSubPix with a half-window from
# the local corner spacing, optionally on a blurred, 2x upsampled copy of the
# board's region), the view keeping the variant with the smallest local
# homography residual. Measured here, not shipped: on some real sets it
# beats every OpenCV variant, on others SB's refinement is clearly better
# (README "Corner detectors on real sets").
# (half-window / smallest corner spacing, blur sigma px, upsampling)
REFINERS: tuple[tuple[float, float, int], ...] = ((0.4, 0.0, 1), (0.6, 1.0, 2))
_REFINE_MAX_WIN = 15

_NEIGHBOURS = np.array([(du, dv) for dv in (-1, 0, 1) for du in (-1, 0, 1) if (du, dv) != (0, 0)],
                       dtype=np.float64)


def local_homography_residual(corners: np.ndarray, rows: int, cols: int) -> float:
    """Self-consistency of a corner grid, pixels.

    For each interior corner, a homography is fitted (DLT, normalised) to its
    8 neighbours' (board grid -> image) positions and the corner's distance to
    the homography's prediction taken. Lens distortion is smooth over two
    corner spacings, so the residual measures the corners' noise.
    corners: (rows*cols, 2) pixels, row-major. Returns the RMS distance, or
    NaN for grids without an interior corner (rows or cols < 3).
    """
    if rows < 3 or cols < 3:
        return float("nan")
    g = np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)
    p = np.stack([g[1 + dv:rows - 1 + dv, 1 + du:cols - 1 + du].reshape(-1, 2)
                  for du, dv in _NEIGHBOURS.astype(int)], axis=1)  # (B, 8, 2)
    centre = g[1:-1, 1:-1].reshape(-1, 2)
    m = p.mean(axis=1, keepdims=True)
    sc = np.sqrt(((p - m) ** 2).sum(-1).mean(-1))[:, None, None] + 1e-12
    q = (p - m) / sc
    nb = p.shape[0]
    u = np.broadcast_to(_NEIGHBOURS[None, :, 0], (nb, 8))
    v = np.broadcast_to(_NEIGHBOURS[None, :, 1], (nb, 8))
    x, y = q[..., 0], q[..., 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    a = np.concatenate([np.stack([u, v, one, zero, zero, zero, -x * u, -x * v, -x], -1),
                        np.stack([zero, zero, zero, u, v, one, -y * u, -y * v, -y], -1)], axis=1)
    # null vector of a: the eigenvector of a^T a with the smallest eigenvalue
    hom = np.linalg.eigh(np.einsum("bki,bkj->bij", a, a))[1][:, :, 0]  # (B, 9); (0, 0) -> (h2, h5) / h8
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = np.stack([hom[:, 2] / hom[:, 8], hom[:, 5] / hom[:, 8]], -1) * sc[:, 0] + m[:, 0]
    d2 = ((pred - centre) ** 2).sum(-1)
    return float(np.sqrt(np.mean(d2))) if np.isfinite(d2).all() else float("inf")


def _refine_variant(roi: np.ndarray, corners: np.ndarray, half_win: int, sigma: float, up: int) -> np.ndarray:
    """cornerSubPix of (N, 2) ROI-pixel corners on ``roi`` blurred by
    ``sigma`` px and upsampled ``up`` times; returns (N, 2) ROI pixels."""
    img = cv2.GaussianBlur(roi, (0, 0), sigma) if sigma > 0 else roi
    if up > 1:
        img = cv2.resize(img, None, fx=up, fy=up, interpolation=cv2.INTER_LINEAR)
    c = np.ascontiguousarray((corners + 0.5) * up - 0.5, dtype=np.float32).reshape(-1, 1, 2)
    cv2.cornerSubPix(img, c, (half_win * up, half_win * up), (-1, -1), _SUBPIX_CRITERIA)
    return (c.reshape(-1, 2).astype(np.float64) + 0.5) / up - 0.5


def refine_corners(gray: np.ndarray, corners: np.ndarray, board: BoardSpec, *, keep: bool = False) -> np.ndarray:
    """Refine located corners at full resolution, choosing by measurement.

    gray: uint8 (H, W); corners: (rows*cols, 2) pixels in OpenCV's order
    (a located, unrefined or SB-refined grid). Each of :data:`REFINERS` is
    run (on the board's region only) and the result with the smallest
    :func:`local_homography_residual` kept; keep=True lets the input corners
    compete as they are. Boards without interior corners get the first
    (plain cornerSubPix) variant. Returns (N, 2) float64.
    """
    corners = np.asarray(corners, dtype=np.float64)
    spacing = _min_corner_spacing(corners, board)
    h, w = gray.shape
    margin = _REFINE_MAX_WIN + 8
    x0 = max(int(np.floor(corners[:, 0].min())) - margin, 0)
    y0 = max(int(np.floor(corners[:, 1].min())) - margin, 0)
    x1 = min(int(np.ceil(corners[:, 0].max())) + margin + 1, w)
    y1 = min(int(np.ceil(corners[:, 1].max())) + margin + 1, h)
    roi = np.ascontiguousarray(gray[y0:y1, x0:x1])
    local = corners - (x0, y0)
    candidates = [corners] if keep else []
    for frac, sigma, up in REFINERS:
        half_win = int(np.clip(frac * spacing, 2, _REFINE_MAX_WIN))
        candidates.append(_refine_variant(roi, local, half_win, sigma, up) + (x0, y0))
        if board.rows < 3 or board.cols < 3:
            break
    if len(candidates) == 1:
        return candidates[0]
    scores = [local_homography_residual(c, board.rows, board.cols) for c in candidates]
    return candidates[int(np.argmin(scores))]


def measured(board: BoardSpec) -> Detector:
    """Classic locate + :func:`refine_corners` (the experimental variant)."""
    def run(g: np.ndarray) -> np.ndarray | None:
        ok, c = cv2.findChessboardCorners(g, (board.cols, board.rows), flags=_CLASSIC_FLAGS)
        if not ok:
            return None
        return canonical_order(refine_corners(g, c.reshape(-1, 2).astype(np.float64), board), board)
    return run



def chessboard_variants(board: BoardSpec) -> dict[str, Detector]:
    size = (board.cols, board.rows)

    def ours(g: np.ndarray) -> np.ndarray | None:
        return find_chessboard(g, board)[0]

    def classic(g: np.ndarray) -> np.ndarray | None:
        ok, c = cv2.findChessboardCorners(g, size, flags=_CLASSIC_FLAGS)
        if not ok:
            return None
        cv2.cornerSubPix(g, c, (11, 11), (-1, -1), _CRIT)
        return canonical_order(c.reshape(-1, 2), board)

    def sb(flags: int) -> Detector:
        def run(g: np.ndarray) -> np.ndarray | None:
            cv2.setRNGSeed(0)
            ok, c = cv2.findChessboardCornersSB(g, size, flags=flags)
            return canonical_order(c.reshape(-1, 2), board) if ok else None
        return run

    def before(g: np.ndarray) -> np.ndarray | None:
        # detector v4: SB at native resolution when the classic detector
        # misses (large images: as ours)
        if max(g.shape) > NATIVE_MAX_SIDE_PX:
            tried: set[int] = set()
            for side in (SEARCH_MAX_SIDE_PX, *RETRY_SIDES_PX):
                factor = round(max(g.shape) / side)
                if factor < 2 or factor in tried:
                    continue
                tried.add(factor)
                c = _find_reduced(g, board, factor, _REDUCED_SB_FLAGS)[0]
                if c is not None:
                    return c
            return None
        c = find_classic(g, board, refine=False)
        if c is not None:
            return canonical_order(refine_symmetric(g, c, board, alt_sigma_frac=None), board)
        for flags in (cv2.CALIB_CB_ACCURACY, _SB_LAST_RESORT_FLAGS):
            c = find_sb(g, board, flags)
            if c is not None:
                return canonical_order(c, board)
        return None

    return {"ours": ours, BEFORE: before, "classic+cornerSubPix": classic, "SB": sb(0),
            "SB+ACCURACY": sb(cv2.CALIB_CB_ACCURACY), EXPERIMENTAL: measured(board)}


def charuco_variants(board: BoardSpec) -> dict[str, Detector]:
    from calib.charuco import detect_charuco, opencv_board

    plain = cv2.aruco.CharucoDetector(opencv_board(board))

    def opencv(g: np.ndarray) -> np.ndarray | None:
        cc, ids, _, _ = plain.detectBoard(g)
        if ids is None or len(ids) < 6:
            return None
        out = np.full((board.n_corners, 2), np.nan)
        out[np.asarray(ids).ravel()] = np.asarray(cc, dtype=np.float64).reshape(-1, 2)
        return out

    return {"ours": lambda g: detect_charuco(g, board), "CharucoDetector": opencv}


def calibration_rms(board: BoardSpec, size: tuple[int, int], names: list[str],
                    corners: list[np.ndarray | None]) -> float:
    """mrcal RMS (px) of a LENSMODEL_OPENCV8 calibration from these corners."""
    from calib.mono import solve_mono

    views = [ViewObservation(n, size, c, None, "bench") for n, c in zip(names, corners, strict=True) if c is not None]
    try:
        return float(solve_mono(views, board, LENSMODEL, "mrcal", size).rms_px)
    except Exception:  # noqa: BLE001 - a failed solve is a table entry, not a crash
        return float("nan")


def run_set(root: Path, name: str, folder: str, pattern: str, board_str: str) -> list[dict]:
    """One row per variant: ms/img, found, RMS (and ratios filled by the caller)."""
    board = parse_board(board_str)
    files = sorted(p for p in (root / folder).glob(pattern) if p.suffix.lower() in _EXT)
    grays = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in files]
    size = (grays[0].shape[1], grays[0].shape[0])
    variants = charuco_variants(board) if board.kind == "charuco" else chessboard_variants(board)
    rows = []
    names = [p.name for p in files]
    outs = []
    for vname, fn in variants.items():
        fn(grays[0])  # warm-up: first-call costs are not per-image costs
        t0 = time.perf_counter()
        out = [fn(g) for g in grays]
        ms = (time.perf_counter() - t0) / len(grays) * 1000
        outs.append(out)
        rows.append({"set": name, "size": size, "n": len(grays), "variant": vname, "ms": ms,
                     "found": sum(c is not None for c in out),
                     "rms": calibration_rms(board, size, names, out)})
    # like for like: only the images every variant found (RMS from fewer,
    # easier views is not comparable); NaN below 4 common images
    common = [i for i in range(len(grays)) if all(o[i] is not None for o in outs)]
    for r, out in zip(rows, outs, strict=True):
        r["n_common"] = len(common)
        r["rms_common"] = (calibration_rms(board, size, [names[i] for i in common], [out[i] for i in common])
                           if len(common) >= 4 else float("nan"))
    return rows


def interleaved_times(root: Path, folder: str, pattern: str, board_str: str, repeats: int) -> tuple[float, float]:
    """(ours, classic + cornerSubPix 11) ms/image on one set: per image the
    minimum of ``repeats`` runs, the two detectors interleaved run by run (a
    shared machine's load hits both alike)."""
    board = parse_board(board_str)
    files = sorted(p for p in (root / folder).glob(pattern) if p.suffix.lower() in _EXT)
    grays = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in files]
    variants = chessboard_variants(board)
    ours, classic = variants["ours"], variants["classic+cornerSubPix"]
    ours(grays[0])
    classic(grays[0])
    t_ours = t_classic = 0.0
    for g in grays:
        a, b = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            ours(g)
            t1 = time.perf_counter()
            classic(g)
            a.append(t1 - t0)
            b.append(time.perf_counter() - t1)
        t_ours += min(a)
        t_classic += min(b)
    return t_ours / len(grays) * 1000, t_classic / len(grays) * 1000


def rendered_degraded(n: int = 12, seed: int = 7) -> tuple[list[np.ndarray], np.ndarray, BoardSpec]:
    """n 1280x960 renders of a 9x6 board through a distorting LENSMODEL_OPENCV8
    camera at strong tilt, blurred (sigma 1.3 px), noisy (5 grey levels),
    vignetted (cos^4 falloff to ~45 % in the corners) and JPEG q85 encoded.
    Returns (grey images, truth (n, N, 2), board)."""
    from calib.testing.synthetic import board_poses, ray_grid, render_view, truth_model

    board = parse_board("chessboard:9x6:0.03")
    model = truth_model("LENSMODEL_OPENCV8", (1280, 960))
    rt = board_poses(model, board, n, seed, tilt_deg=45.0)
    rays = ray_grid(model)
    yy, xx = np.mgrid[0:960, 0:1280].astype(np.float64)
    r2 = ((xx - 640) ** 2 + (yy - 480) ** 2) / (1000.0 ** 2)
    vignette = 1.0 / (1.0 + r2) ** 2
    imgs, truth = [], []
    for i in range(n):
        img, q = render_view(model, board, rt[i], seed + 100 + i, rays=rays, blur_sigma_px=1.3, noise_grey=5.0)
        img = np.clip(img * vignette, 0, 255).astype(np.uint8)
        img = cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])[1], cv2.IMREAD_GRAYSCALE)
        imgs.append(img)
        truth.append(q)
    return imgs, np.asarray(truth), board


def run_rendered(n: int = 12) -> list[dict]:
    imgs, truth, board = rendered_degraded(n)
    rows = []
    for vname, fn in chessboard_variants(board).items():
        t0 = time.perf_counter()
        out = [fn(g) for g in imgs]
        ms = (time.perf_counter() - t0) / len(imgs) * 1000
        d = [np.linalg.norm(c - q, axis=-1) for c, q in zip(out, truth, strict=True) if c is not None]
        err = float(np.sqrt(np.mean(np.concatenate(d) ** 2))) if d else float("nan")
        # the same images each variant found, for a like-for-like error
        rows.append({"variant": vname, "ms": ms, "found": len(d), "n": n, "err": err, "out": out})
    common = [i for i in range(n) if all(r["out"][i] is not None for r in rows)]
    for r in rows:
        d = [np.linalg.norm(r["out"][i] - truth[i], axis=-1) for i in common]
        r["err_common"] = float(np.sqrt(np.mean(np.concatenate(d) ** 2))) if d else float("nan")
        r["n_common"] = len(common)
        del r["out"]
    return rows

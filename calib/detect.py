"""Calibration-board corner detection (OpenCV), in the canonical corner order.

Chessboards: ``findChessboardCornersSB`` first, then the classic
``findChessboardCorners`` + ``cornerSubPix`` (SB misses boards on some real
sets, e.g. photonvision_gloworm: SB with EXHAUSTIVE|ACCURACY 5/25, with
ACCURACY 15/25, classic 25/25). Large images (longer side > 1600 px) are
searched on a reduced copy and the corners refined at full resolution with
``cornerSubPix`` (SB with ACCURACY costs ~12 s per 4000x3000 image; this
path ~30 ms with a smaller corner error, bench/bench_detect.py). The copy is
~640 px first (then ~1000, then ~2000 px; integer reduction factors), and
the full-resolution window is sized from the image's size alone, so the
copy a board was found on does not change its corners (1e-4 px against a
1000 px search on the 1920x1080 picam set and the 4000x3000 renders, at
about half the cost; docs/detection.md).
ChArUco boards go to ``calib.charuco.detect_charuco``.

Canonical order (see calib.boards): row-major, index = row*cols + col. A
chessboard detector cannot tell a 180-degree-rotated board (or, for square
grids, a 90-degree one) from the original, so the order it reports is put
into a canonical form from its appearance in the image:

1. handedness: the board's +x (col) and +y (row) axes must appear clockwise
   in the image (x right, y down), as for a board seen from its front;
   otherwise the columns are reversed;
2. rotation: of the grid's symmetries (180 degrees; also +-90 degrees for a
   square grid) the one whose +x axis points most nearly along the image's
   +x is chosen. Two views of the same board (or two cameras of a stereo
   pair) thus agree unless the board is rolled near the ambiguity angle
   (+-90 degrees; +-45 degrees for square grids).
"""
from __future__ import annotations

import os
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed

import cv2
import numpy as np

from calib.boards import BoardSpec
from calib.errors import CalibError, ImageError
from calib.io.images import as_gray, decode_gray
from calib.types import ImageInput, ProgressFn, ViewObservation, no_progress

# Images whose longer side exceeds NATIVE_MAX_SIDE_PX are searched on a copy
# reduced to SEARCH_MAX_SIDE_PX (then, if not found, to each larger of
# RETRY_SIDES_PX: boards too small to find at 640 px).
NATIVE_MAX_SIDE_PX = 1600
SEARCH_MAX_SIDE_PX = 640
RETRY_SIDES_PX = (1000, 2000)
# the full-resolution cornerSubPix window is sized for a copy of this side,
# whichever copy found the board
REFINE_REF_SIDE_PX = 1000
# SB's EXHAUSTIVE search costs ~1.5x and, on some real sets (gloworm), finds
# fewer boards than without it: it is the last resort, after the classic one.
_SB_FLAGS = cv2.CALIB_CB_ACCURACY
_SB_LAST_RESORT_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
_REDUCED_SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE
_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
# findChessboardCornersSB draws from OpenCV's (per-thread) global RNG, so
# without a reseed its answer depends on the calls made before it in that
# thread: the same image could be found or not, run to run.
SB_RNG_SEED = 0

NOT_DETECTED = "board not detected"

# Bump when the corners returned for the same image change: corner caches
# (calib.testing.datasets) fold it into their keys.
DETECTOR_VERSION = "3"


# ---------------------------------------------------------------- ordering
def canonical_order(corners: np.ndarray, board: BoardSpec) -> np.ndarray:
    """Put a full chessboard detection into the canonical corner order.

    corners: (rows*cols, 2) pixels as OpenCV returns them for patternSize
             (cols, rows): ``cols`` points per row, in some symmetric order.
    Returns (rows*cols, 2) float64 in canonical order (module docstring).
    """
    g = np.asarray(corners, dtype=np.float64).reshape(board.rows, board.cols, 2)
    if _handedness(g) < 0:
        g = g[:, ::-1]
    candidates = [g, g[::-1, ::-1]]
    if board.rows == board.cols:
        # 90-degree rotations of a square grid (keep handedness)
        candidates += [np.rot90(g, 1), np.rot90(g, -1)]
    best = max(candidates, key=_x_axis_alignment)
    return np.ascontiguousarray(best.reshape(-1, 2))


def _axes(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean image directions (2,) of the grid's +col and +row steps."""
    u = (g[:, 1:] - g[:, :-1]).reshape(-1, 2).mean(axis=0)
    v = (g[1:, :] - g[:-1, :]).reshape(-1, 2).mean(axis=0)
    return u, v


def _handedness(g: np.ndarray) -> float:
    u, v = _axes(g)
    return float(u[0] * v[1] - u[1] * v[0])  # > 0: clockwise in image (y down)


def _x_axis_alignment(g: np.ndarray) -> float:
    u, _ = _axes(g)
    return float(u[0] / (np.hypot(*u) + 1e-12))


# ---------------------------------------------------------------- detectors
def _min_corner_spacing(corners: np.ndarray, board: BoardSpec) -> float:
    g = corners.reshape(board.rows, board.cols, 2)
    d = []
    if board.cols > 1:
        d.append(np.linalg.norm(np.diff(g, axis=1), axis=-1).min())
    if board.rows > 1:
        d.append(np.linalg.norm(np.diff(g, axis=0), axis=-1).min())
    return float(min(d))


def _subpix(gray: np.ndarray, corners: np.ndarray, board: BoardSpec, max_win: int = 15) -> np.ndarray:
    """cornerSubPix with a window sized to the corner spacing.

    The half-window is ~40 % of the smallest corner spacing (so a window
    never reaches a neighbouring corner), clamped to [2, max_win] px.
    corners: (N, 2) initial estimates; returns refined (N, 2) float64.
    """
    spacing = _min_corner_spacing(corners, board)
    win = int(np.clip(0.4 * spacing, 2, max_win))
    c = np.ascontiguousarray(corners, dtype=np.float32).reshape(-1, 1, 2)
    cv2.cornerSubPix(gray, c, (win, win), (-1, -1), _SUBPIX_CRITERIA)
    return c.reshape(-1, 2).astype(np.float64)


def find_sb(gray: np.ndarray, board: BoardSpec, flags: int = _SB_FLAGS) -> np.ndarray | None:
    """findChessboardCornersSB; (N, 2) in OpenCV's order or None. The RNG
    is reseeded first: the same image always gives the same answer."""
    cv2.setRNGSeed(SB_RNG_SEED)
    ok, c = cv2.findChessboardCornersSB(gray, (board.cols, board.rows), flags=flags)
    if not ok or c is None:
        return None
    return c.reshape(-1, 2).astype(np.float64)


def find_classic(gray: np.ndarray, board: BoardSpec, refine: bool = True) -> np.ndarray | None:
    """Classic findChessboardCorners (+ cornerSubPix); (N, 2) or None."""
    ok, c = cv2.findChessboardCorners(gray, (board.cols, board.rows), flags=_CLASSIC_FLAGS)
    if not ok or c is None:
        return None
    c = c.reshape(-1, 2).astype(np.float64)
    return _subpix(gray, c, board) if refine else c


def find_chessboard(
    gray: np.ndarray,
    board: BoardSpec,
    *,
    search_max_side: int = SEARCH_MAX_SIDE_PX,
    reduced_sb_flags: int = _REDUCED_SB_FLAGS,
) -> tuple[np.ndarray | None, str | None]:
    """Detect a full chessboard in a grey image.

    gray: uint8 (H, W).
    search_max_side: images whose longer side exceeds NATIVE_MAX_SIDE_PX are
        searched on a copy reduced to this size (INTER_AREA; if not found,
        to each larger size of RETRY_SIDES_PX), found corners refined with
        cornerSubPix at full resolution.
    reduced_sb_flags: findChessboardCornersSB flags on the reduced copy, where
        SB backs up the classic detector (ACCURACY is pointless there: the
        full-resolution refinement decides).
    Native-resolution order: SB (ACCURACY), classic + cornerSubPix, SB
    (EXHAUSTIVE | ACCURACY). Reduced-copy order: classic, SB.
    Returns (corners (rows*cols, 2) float64 pixels in canonical order, detector
    name) or (None, None) when not found. Detector names: "sb", "classic",
    "sb-exhaustive" (native resolution) and "sb@1/S", "classic@1/S" (searched
    at 1/S scale).
    """
    h, w = gray.shape
    if max(w, h) <= NATIVE_MAX_SIDE_PX:
        c = find_sb(gray, board)
        if c is not None:
            return canonical_order(c, board), "sb"
        c = find_classic(gray, board)
        if c is not None:
            return canonical_order(c, board), "classic"
        c = find_sb(gray, board, _SB_LAST_RESORT_FLAGS)
        if c is not None:
            return canonical_order(c, board), "sb-exhaustive"
        return None, None

    # a board too small to find at the reduced size gets more chances, larger;
    # integer factors: INTER_AREA is a plain block mean then (~3x faster)
    tried: set[int] = set()
    for side in (search_max_side, *(s for s in RETRY_SIDES_PX if s > search_max_side)):
        factor = round(max(w, h) / side)
        if factor < 2 or factor in tried:
            continue
        tried.add(factor)
        found = _find_reduced(gray, board, factor, reduced_sb_flags)
        if found[0] is not None:
            return found
    return None, None


def _find_reduced(
    gray: np.ndarray, board: BoardSpec, factor: int, sb_flags: int
) -> tuple[np.ndarray | None, str | None]:
    """Search a copy reduced by the integer ``factor`` (the image cropped to
    a multiple of it, so each copy pixel is the mean of factor x factor
    pixels); refine at full resolution."""
    h, w = gray.shape
    hc, wc = h // factor * factor, w // factor * factor
    small = cv2.resize(gray[:hc, :wc], (wc // factor, hc // factor), interpolation=cv2.INTER_AREA)
    sx = sy = float(factor)
    tag = f"@1/{factor}"
    # On the reduced copy only the board's location matters (the corners are
    # refined at full resolution), so the cheap classic detector goes first
    # (~10 ms vs SB's ~150 ms at 1000 px); SB catches what it misses.
    finders = (
        # no cornerSubPix on the reduced copy: its corners only seed the
        # full-resolution one below (same corners to ~1e-3 px, less time)
        ("classic", lambda g: find_classic(g, board, refine=False)),
        ("sb", lambda g: find_sb(g, board, sb_flags)),
    )
    for name, finder in finders:
        c = finder(small)
        if c is None:
            continue
        # pixel centres: full = (small + 0.5) * s - 0.5
        c_full = np.column_stack(((c[:, 0] + 0.5) * sx - 0.5, (c[:, 1] + 0.5) * sy - 0.5))
        # the window must cover the initial error (a fraction of a reduced
        # pixel); larger windows also average more edge pixels: on 4000x3000
        # renders a 20 px half-window gives 0.029 px RMS, 8 px 0.034 px. It
        # depends on the image's size only, not on the copy searched.
        ref_scale = max(w, h) / REFINE_REF_SIDE_PX
        c_full = _subpix(gray, c_full, board, max_win=int(np.clip(5 * ref_scale, 8, 24)))
        return canonical_order(c_full, board), name + tag
    return None, None


# ---------------------------------------------------------------- views
def detect_view(name: str, gray: np.ndarray, board: BoardSpec) -> ViewObservation:
    """Detect the board in one decoded grey image (uint8 (H, W)).

    Returns a ViewObservation with (n_corners, 2) corners in canonical order
    (NaN rows for corners not seen, ChArUco only), or reason "board not
    detected".
    """
    h, w = gray.shape[:2]
    if board.kind == "charuco":
        from calib.charuco import detect_charuco  # written separately; imported lazily

        corners = detect_charuco(gray, board)
        if corners is None or not np.isfinite(corners[:, 0]).any():
            return ViewObservation(name, (w, h), None, NOT_DETECTED)
        return ViewObservation(name, (w, h), np.asarray(corners, dtype=np.float64), None, "charuco")
    if board.kind != "chessboard":
        raise CalibError(f"unsupported board kind {board.kind!r}")
    corners, detector = find_chessboard(gray, board)
    if corners is None:
        return ViewObservation(name, (w, h), None, NOT_DETECTED)
    return ViewObservation(name, (w, h), corners, None, detector)


def load_gray(image: ImageInput) -> np.ndarray:
    """The grey uint8 (H, W) pixels of an ImageInput (decoding its bytes).
    Raises ImageError."""
    if image.pixels is not None:
        return as_gray(image.pixels, image.name)
    if image.data is None:
        raise ImageError(f"{image.name}: no image data", {"image": image.name})
    return decode_gray(image.data, image.name)


def _detect_one(image: ImageInput, board: BoardSpec) -> ViewObservation:
    try:
        gray = load_gray(image)
    except ImageError as e:
        msg = e.message
        prefix = f"{image.name}: "
        if msg.startswith(prefix):
            msg = msg[len(prefix):]
        return ViewObservation(image.name, None, None, f"unreadable image: {msg}")
    return detect_view(image.name, gray, board)


def default_workers() -> int:
    """Detection threads: the CPUs this process may use (OpenCV releases the GIL)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - non-Linux
        n = os.cpu_count() or 1
    return max(1, n)


def detect_images(
    images: list[ImageInput],
    board: BoardSpec,
    progress: ProgressFn = no_progress,
    workers: int | None = None,
) -> list[ViewObservation]:
    """Detect the board in every image, in parallel threads.

    Returns one ViewObservation per input image, in input order. Reasons for
    unusable views: "unreadable image: ...", "board not detected", and
    "wrong image size WxH, expected WxH" for images whose size differs from
    the most common size among the readable ones (ties: the earliest image's
    size wins). progress("detect", done, total) is called as images finish.
    """
    n = len(images)
    out: list[ViewObservation | None] = [None] * n
    progress("detect", 0, n)
    workers = default_workers() if workers is None else max(1, int(workers))
    if workers == 1 or n <= 1:
        for i, im in enumerate(images):
            out[i] = _detect_one(im, board)
            progress("detect", i + 1, n)
    else:
        with ThreadPoolExecutor(max_workers=min(workers, n)) as pool:
            futs = {pool.submit(_detect_one, im, board): i for i, im in enumerate(images)}
            for done, fut in enumerate(as_completed(futs), start=1):
                out[futs[fut]] = fut.result()
                progress("detect", done, n)
    views: list[ViewObservation] = [v for v in out if v is not None]
    return mark_wrong_sizes(views)


def mark_wrong_sizes(views: list[ViewObservation]) -> list[ViewObservation]:
    """Give views whose imagersize differs from the majority size the reason
    "wrong image size WxH, expected WxH" (their corners are dropped)."""
    sizes = [v.imagersize for v in views if v.imagersize is not None]
    if not sizes:
        return views
    counts = Counter(sizes)
    top = max(counts.values())
    expected = next(s for s in sizes if counts[s] == top)  # earliest among the most common
    for v in views:
        if v.imagersize is not None and v.imagersize != expected:
            v.reason = (
                f"wrong image size {v.imagersize[0]}x{v.imagersize[1]}, "
                f"expected {expected[0]}x{expected[1]}"
            )
            v.corners = None
    return views

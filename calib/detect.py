"""Calibration-board corner detection (OpenCV), in the canonical corner order.

Chessboards at native resolution: the classic ``findChessboardCorners``
locates the board, each corner is then moved to the centre of the image's
local point symmetry (:func:`refine_symmetric`); boards the classic detector
misses go to ``findChessboardCornersSB``: on a copy reduced to ~640 px
(no flags, then EXHAUSTIVE; corners refined at full resolution) for images
of 960 px and more, else at native resolution (ACCURACY, then EXHAUSTIVE |
ACCURACY). On every real chessboard set this finds at least the views SB +
ACCURACY first did (SB misses boards on some sets, e.g. photonvision_gloworm:
SB with EXHAUSTIVE|ACCURACY 5/25, with ACCURACY 15/25, classic 25/25) with a
lower calibration RMS on all but one (udacity, +0.4 %), at ~1.1-1.5x the
classic detector's cost instead of 5-65x (docs/detection.md). Large images (longer side > 1600 px) are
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
# ... and at least this half-window. 10-15 px (OpenCV's tutorial 11 px: the
# corners of classic + cornerSubPix 11 at full resolution) lower the picam
# 1920x1080 set's calibration RMS from 1.021x to 1.000-1.005x that variant's,
# but move bench_job's default 20-image job's cy by 0.25-0.52 % (fx up to
# 0.55 %): not changed (docs/detection.md)
LARGE_MIN_WIN_PX = 8
# SB's EXHAUSTIVE search costs ~1.5x and, on some real sets (gloworm), finds
# fewer boards than without it: it is the last resort, after the classic one.
_SB_FLAGS = cv2.CALIB_CB_ACCURACY
_SB_LAST_RESORT_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
_REDUCED_SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE
# native-resolution images the classic detector misses, longer side >= ~1.5x
# SEARCH_MAX_SIDE_PX: SB on a reduced copy, these flags in turn
_REDUCED_FALLBACK_SB_FLAGS = (0, cv2.CALIB_CB_EXHAUSTIVE)
_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
# findChessboardCornersSB draws from OpenCV's (per-thread) global RNG, so
# without a reseed its answer depends on the calls made before it in that
# thread: the same image could be found or not, run to run.
SB_RNG_SEED = 0

NOT_DETECTED = "board not detected"

# Bump when the corners returned for the same image change: corner caches
# (calib.testing.datasets) fold it into their keys.
DETECTOR_VERSION = "6"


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


# Point-symmetry refinement (docs/detection.md): a chessboard corner is the
# centre of a point symmetry of the image around it (also under perspective,
# to first order: an affine map keeps it), so each corner is moved to the p
# minimising
#     sum_u w(u) (I(p + u) - I(p - u))^2
# over a window of offsets u (Gauss-Newton, the Jacobian by central
# differences), on the image smoothed by a Gaussian of SYM_SIGMA_FRAC x the
# median corner spacing. The window's half-size is SYM_HALF_FRAC x each
# corner's own spacing, sampled (bilinear) on a SYM_SAMPLES^2 grid with cone
# weights 1 - |u|: the same normalised offsets for every corner, so all the
# corners of an image are refined at once (one cv2.remap per iteration).
# Measured on the 17 real chessboard sets against cornerSubPix (window
# sizes, blur, upsampling), a quadratic saddle-point fit and SB's refinement.
SYM_HALF_FRAC = 0.5
SYM_SIGMA_FRAC = 0.03
# Then SYM_ALT_ITERS Gauss-Newton steps from that result on the image smoothed
# by SYM_ALT_SIGMA_FRAC x the spacing instead, each corner keeping the result
# whose variance estimate (the weighted residual sum times tr((J^T W J)^-1),
# from the last system solved) is smaller: the photonvision lifecam images
# want the larger smoothing, picam 640 and udacity the smaller; one global
# sigma fits neither (docs/detection.md). The larger smoothing is filtered
# from the smaller one, on a half-resolution copy when its sigma is at least
# SYM_ALT_HALFRES_SIGMA_PX (the same figures; gloworm's refinement 3.6 ->
# 1.7 ms).
SYM_ALT_SIGMA_FRAC = 0.05
SYM_ALT_ITERS = 1
SYM_ALT_HALFRES_SIGMA_PX = 2.5
SYM_SAMPLES = 15
# a corner whose grid second difference exceeds SYM_CURV_REF x its spacing
# (strong distortion or perspective) gets a window smaller in proportion,
# down to SYM_CURV_MIN_FACTOR x
SYM_CURV_REF = 0.1
SYM_CURV_MIN_FACTOR = 0.5
SYM_ITERS = 4
SYM_FALLBACK_ITERS = 6  # from SB's corners on a reduced copy (further off)
SYM_TOL_PX = 0.01


def _sym_offsets(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised offsets of one half plane (u and -u are a pair) in [-1, 1]^2
    and their cone weights 1 - |u| (> 0 only); float32 (K,) each."""
    t = np.linspace(-1.0, 1.0, m)
    yy, xx = np.meshgrid(t, t, indexing="ij")
    x, y = xx.ravel(), yy.ravel()
    w = 1.0 - np.hypot(x, y)
    keep = ((y > 0) | ((y == 0) & (x > 0))) & (w > 0)
    return x[keep].astype(np.float32), y[keep].astype(np.float32), w[keep].astype(np.float32)


def _sym_layout(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sample layout of one corner, (1, 10K) float32 each: normalised
    offsets (x, y) and fixed shifts (x, y, px) of 5 sample sets (at the
    offsets, then +-0.5 px in x, then in y: central differences), each set
    the K offsets u then the K offsets -u; and the cone weights (K,)."""
    ux, uy, wt = _sym_offsets(m)
    k = ux.size
    sign = np.concatenate([ux, -ux]), np.concatenate([uy, -uy])
    nx = np.tile(sign[0], 5)[None, :]
    ny = np.tile(sign[1], 5)[None, :]
    shift = np.repeat(np.array([(0, 0), (0.5, 0), (-0.5, 0), (0, 0.5), (0, -0.5)], np.float32), 2 * k, axis=0)
    return nx, ny, shift[None, :, 0].copy(), shift[None, :, 1].copy(), wt


_SYM_LAYOUTS = {SYM_SAMPLES: _sym_layout(SYM_SAMPLES)}


def _local_spacing(corners: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(N,) distance from each corner of a (rows*cols, 2) grid to its nearest
    grid neighbour, pixels; inf where no neighbour was seen (NaN rows: corners
    not seen, ChArUco)."""
    g = corners.reshape(rows, cols, 2)
    d = np.full((rows, cols), np.inf)
    # fmin ignores the NaN distances of corners not seen
    if cols > 1:
        e = g[:, 1:] - g[:, :-1]
        dx = np.sqrt(e[..., 0] ** 2 + e[..., 1] ** 2)
        np.fmin(d[:, 1:], dx, out=d[:, 1:])
        np.fmin(d[:, :-1], dx, out=d[:, :-1])
    if rows > 1:
        e = g[1:] - g[:-1]
        dy = np.sqrt(e[..., 0] ** 2 + e[..., 1] ** 2)
        np.fmin(d[1:], dy, out=d[1:])
        np.fmin(d[:-1], dy, out=d[:-1])
    return d.reshape(-1)


def _local_curvature(corners: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(N,) second difference of each corner along the grid's rows and
    columns (the larger; 0 at the ends and next to corners not seen), pixels:
    lens distortion and perspective bend the grid, and break the point
    symmetry of larger windows."""
    g = corners.reshape(rows, cols, 2)
    k = np.zeros((rows, cols))
    if cols > 2:
        e = g[:, :-2] - 2 * g[:, 1:-1] + g[:, 2:]
        k[:, 1:-1] = np.sqrt(e[..., 0] ** 2 + e[..., 1] ** 2)
    if rows > 2:
        e = g[:-2] - 2 * g[1:-1] + g[2:]
        np.fmax(k[1:-1], np.sqrt(e[..., 0] ** 2 + e[..., 1] ** 2), out=k[1:-1])
    k[np.isnan(k)] = 0.0
    return k.reshape(-1)


def refine_symmetric(
    gray: np.ndarray,
    corners: np.ndarray,
    board: BoardSpec,
    *,
    half_frac: float = SYM_HALF_FRAC,
    sigma_frac: float = SYM_SIGMA_FRAC,
    iters: int = SYM_ITERS,
    samples: int = SYM_SAMPLES,
    curv_ref: float | None = SYM_CURV_REF,
    curv_min_factor: float = SYM_CURV_MIN_FACTOR,
    alt_sigma_frac: float | None = SYM_ALT_SIGMA_FRAC,
) -> np.ndarray:
    """Point-symmetry refinement of located chessboard corners (see above).

    gray: uint8 (H, W); corners: (rows*cols, 2) pixels in grid order (e.g.
    the classic detector's unrefined corners, within ~1 px); NaN rows
    (corners not seen) stay NaN, and a corner none of whose grid neighbours
    was seen is left as it is (no spacing to size its window). A corner's
    step is limited to half its window per iteration; corners whose system
    is singular stay put. alt_sigma_frac (larger than sigma_frac): the
    refinement continues from its result with this smoothing and each corner
    keeps the one with the smaller variance estimate (None: sigma_frac's
    only, detector v5's corners). Returns (N, 2) float64.
    """
    c = np.array(corners, dtype=np.float64).reshape(-1, 2)
    spacing = _local_spacing(c, board.rows, board.cols)
    use = np.isfinite(spacing) & np.isfinite(c[:, 0]) & np.isfinite(c[:, 1])
    n = int(np.count_nonzero(use))
    if n == 0:
        return c
    every = n == use.size
    if not every:
        spacing = spacing[use]
    half = half_frac * spacing
    if curv_ref:
        q = _local_curvature(c, board.rows, board.cols)
        q = (q if every else q[use]) / spacing
        with np.errstate(divide="ignore"):
            half *= np.clip(curv_ref / q, curv_min_factor, 1.0)
    np.maximum(half, 2.0, out=half)
    s = np.sort(spacing)
    median = 0.5 * float(s[(n - 1) // 2] + s[n // 2])
    sigma = max(0.5, sigma_frac * median)
    alt = None if alt_sigma_frac is None else max(0.5, alt_sigma_frac * median)
    p = _refine_symmetric_windows(gray, c if every else c[use], half, sigma, iters, samples, alt)
    if every:
        return p
    c[use] = p
    return c


def _refine_symmetric_windows(
    gray: np.ndarray, c: np.ndarray, half: np.ndarray, sigma: float, iters: int, samples: int,
    alt_sigma: float | None = None,
) -> np.ndarray:
    """refine_symmetric's iterations: (N, 2) corners, (N,) window half-sizes
    (px), the smoothing sigma (px); with alt_sigma (px), then SYM_ALT_ITERS
    iterations from the result on the image smoothed by alt_sigma instead,
    each corner keeping the result with the smaller variance estimate (from
    the last system solved, up to a common factor: r^T W r
    tr((J^T W J)^-1)). Returns (N, 2) float64."""
    h, w = gray.shape
    pad = int(np.ceil(half.max())) + 3
    x0 = max(int(np.floor(c[:, 0].min())) - pad, 0)
    y0 = max(int(np.floor(c[:, 1].min())) - pad, 0)
    x1 = min(int(np.ceil(c[:, 0].max())) + pad + 1, w)
    y1 = min(int(np.ceil(c[:, 1].max())) + pad + 1, h)
    # GaussianBlur's kernel (+-3 sigma; OpenCV's default for float images:
    # +-4), filtering the uint8 pixels straight into float32
    kernel = cv2.getGaussianKernel(2 * int(np.ceil(3 * sigma)) + 1, sigma, cv2.CV_32F)
    img = cv2.sepFilter2D(gray[y0:y1, x0:x1], cv2.CV_32F, kernel, kernel)
    if samples not in _SYM_LAYOUTS:
        _SYM_LAYOUTS[samples] = _sym_layout(samples)
    nx, ny, sx, sy, wt = _SYM_LAYOUTS[samples]
    k = wt.size
    hf = half.astype(np.float32)[:, None]
    # sample positions relative to the corner, (N, 10K): 5 sets (at the
    # offsets, +-0.5 px in x, +-0.5 px in y), each +u then -u
    dx = hf * nx + sx
    dy = hf * ny + sy
    loc = c - (x0, y0)
    limit = 0.5 * half[:, None]
    f = np.empty((c.shape[0], 3, k))
    loc, var = _symmetry_steps(img, loc, dx, dy, wt, limit, f, iters, half_res=False)
    if alt_sigma is None:
        return loc + (x0, y0)
    # the larger smoothing from the smaller (a Gaussian of both sigmas'
    # quadratic difference), started from the first result
    half_res = alt_sigma >= SYM_ALT_HALFRES_SIGMA_PX
    if half_res:
        # a smooth image: on a copy of half the resolution (its 2x2 means add
        # a variance of 1/4 px^2), ~4x cheaper to filter
        hh, ww = img.shape[0] // 2 * 2, img.shape[1] // 2 * 2
        img = cv2.resize(img[:hh, :ww], (ww // 2, hh // 2), interpolation=cv2.INTER_AREA)
        extra = 0.5 * float(np.sqrt(max(alt_sigma**2 - sigma**2 - 0.25, 0.04)))
    else:
        extra = float(np.sqrt(max(alt_sigma**2 - sigma**2, 0.01)))
    kernel = cv2.getGaussianKernel(2 * int(np.ceil(3 * extra)) + 1, extra, cv2.CV_32F)
    img = cv2.sepFilter2D(img, cv2.CV_32F, kernel, kernel)
    alt, alt_var = _symmetry_steps(img, loc.copy(), dx, dy, wt, limit, f, SYM_ALT_ITERS, half_res=half_res)
    better = alt_var < var
    loc[better] = alt[better]
    return loc + (x0, y0)


def _symmetry_steps(img: np.ndarray, loc: np.ndarray, dx: np.ndarray, dy: np.ndarray, wt: np.ndarray,
                    limit: np.ndarray, f: np.ndarray, iters: int, *, half_res: bool
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``iters`` Gauss-Newton steps of the point-symmetry fit on the
    smoothed ``img`` (half_res: a copy of half the resolution) from ``loc``
    (N, 2, moved in place), the sample offsets dx, dy (N, 10K), weights wt,
    step limits (N, 1) and a scratch buffer f (N, 3, K). Returns (loc, the
    variance estimate (N,) of the last system: r^T W r tr((J^T W J)^-1), up
    to a common factor; inf where it is singular)."""
    k = wt.size
    for _ in range(iters):
        lf = loc.astype(np.float32)
        mx, my = dx + lf[:, 0:1], dy + lf[:, 1:2]
        if half_res:  # full-resolution x -> x / 2 - 1/4 on the half copy
            mx, my = mx * 0.5 - 0.25, my * 0.5 - 0.25
        v = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        # pair differences (I at +u minus I at -u) of the 5 sample sets, then
        # the Jacobian's rows d/dx, d/dy (central differences) and the residual
        v = v.reshape(-1, 5, 2, k)
        d = v[:, :, 0] - v[:, :, 1]  # (N, 5, K)
        np.subtract(d[:, 1::2], d[:, 2::2], out=f[:, :2])
        f[:, 2] = d[:, 0]
        m = np.matmul(f * wt, f.transpose(0, 2, 1))  # (N, 3, 3): J^T W J | J^T W r
        a00, a01, a11 = m[:, 0, 0], m[:, 0, 1], m[:, 1, 1]
        g0, g1 = m[:, 0, 2], m[:, 1, 2]
        det = a00 * a11 - a01 * a01
        ok = det > 1e-9 * (a00 + a11) ** 2
        det = np.where(ok, det, 1.0)
        step = np.stack([a01 * g1 - a11 * g0, a01 * g0 - a00 * g1], axis=1) / det[:, None]
        step = np.clip(step, -limit, limit) * ok[:, None]
        loc += step
        if float(np.abs(step).max(initial=0.0)) < SYM_TOL_PX:
            break
    return loc, np.where(ok, m[:, 2, 2] * (a00 + a11) / det, np.inf)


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
    Native-resolution order: classic + :func:`refine_symmetric`; then, for
    images whose longer side is >= 1.5x search_max_side, SB (no flags, then
    EXHAUSTIVE) on a copy reduced by the integer factor nearest to it, its
    corners refined by :func:`refine_symmetric` at full resolution; smaller
    images SB (ACCURACY), SB (EXHAUSTIVE | ACCURACY) at native resolution.
    Reduced-copy order (large images): classic, SB.
    Returns (corners (rows*cols, 2) float64 pixels in canonical order, detector
    name) or (None, None) when not found. Detector names: "sb", "classic",
    "sb-exhaustive" (native resolution) and "sb@1/S", "classic@1/S" (searched
    at 1/S scale).
    """
    h, w = gray.shape
    if max(w, h) <= NATIVE_MAX_SIDE_PX:
        c = find_classic(gray, board, refine=False)
        if c is not None:
            return canonical_order(refine_symmetric(gray, c, board), board), "classic"
        factor = round(max(w, h) / search_max_side)
        if factor >= 2:
            # SB at native resolution costs ~0.5-2.5 s per image this size
            # without a board; on the reduced copy ~25-50 ms
            return _find_sb_reduced(gray, board, factor)
        c = find_sb(gray, board)
        if c is not None:
            return canonical_order(c, board), "sb"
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


def _reduced(gray: np.ndarray, factor: int) -> np.ndarray:
    """A copy reduced by the integer ``factor`` (the image cropped to a
    multiple of it, so each copy pixel is the mean of factor x factor pixels)."""
    h, w = gray.shape
    hc, wc = h // factor * factor, w // factor * factor
    return cv2.resize(gray[:hc, :wc], (wc // factor, hc // factor), interpolation=cv2.INTER_AREA)


def _upscaled(c: np.ndarray, factor: int) -> np.ndarray:
    """Corners found on a copy reduced by ``factor``, in full-resolution
    pixels (pixel centres: full = (small + 0.5) * factor - 0.5)."""
    return (c + 0.5) * float(factor) - 0.5


def _find_sb_reduced(gray: np.ndarray, board: BoardSpec, factor: int) -> tuple[np.ndarray | None, str | None]:
    """The SB fallback of a native-resolution image the classic detector
    missed: SB (no flags, then EXHAUSTIVE) on a copy reduced by ``factor``,
    the corners then refined at full resolution by :func:`refine_symmetric`
    (they start within ~3 px: its steps reach a quarter of the spacing)."""
    small = _reduced(gray, factor)
    for flags in _REDUCED_FALLBACK_SB_FLAGS:
        c = find_sb(small, board, flags)
        if c is not None:
            c = refine_symmetric(gray, _upscaled(c, factor), board, iters=SYM_FALLBACK_ITERS)
            return canonical_order(c, board), f"sb@1/{factor}"
    return None, None


def _find_reduced(
    gray: np.ndarray, board: BoardSpec, factor: int, sb_flags: int, min_win: int = LARGE_MIN_WIN_PX
) -> tuple[np.ndarray | None, str | None]:
    """Search a copy reduced by the integer ``factor`` (:func:`_reduced`);
    refine at full resolution (cornerSubPix, half-window min_win..24 px)."""
    h, w = gray.shape
    small = _reduced(gray, factor)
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
        c_full = _upscaled(c, factor)
        # the window must cover the initial error (a fraction of a reduced
        # pixel); larger windows also average more edge pixels: on 4000x3000
        # renders a 20 px half-window gives 0.029 px RMS, 8 px 0.034 px. It
        # depends on the image's size only, not on the copy searched.
        ref_scale = max(w, h) / REFINE_REF_SIDE_PX
        c_full = _subpix(gray, c_full, board, max_win=int(np.clip(5 * ref_scale, min_win, 24)))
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

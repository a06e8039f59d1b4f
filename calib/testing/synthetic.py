"""Known-truth calibration data: synthetic corner observations and rendered
chessboard images from a known mrcal camera model (with distortion).

All randomness comes from a seed, so tests and benches are repeatable.

- :func:`truth_model`: a plausible camera for a lens model and imager size;
- :func:`camera_model`: a camera with a chosen focal length, principal
  point and distortion (unusual cameras for the plausibility checks);
- :func:`board_poses`: board poses fully in view (with the white margin);
- :func:`synthetic_views`: exact projections + Gaussian pixel noise, via
  ``mrcal.synthesize_board_observations``;
- :func:`render_view` / :func:`render_views`: an anti-aliased, slightly
  blurred, noisy grey image of the board at a pose, and the exact
  projections of its inner corners (:func:`ray_grid` precomputes the
  per-pixel rays a camera's renders share).
"""
from __future__ import annotations

import cv2
import mrcal
import numpy as np

from calib.boards import BoardSpec
from calib.types import ViewObservation

# distortion of the truth cameras (mrcal order after fx fy cx cy)
_DISTORTION = {
    "LENSMODEL_OPENCV4": [-0.12, 0.06, 2e-4, -1e-4],
    "LENSMODEL_OPENCV5": [-0.12, 0.06, 2e-4, -1e-4, -0.01],
    "LENSMODEL_OPENCV8": [-0.12, 0.06, 2e-4, -1e-4, -0.01, 0.02, 0.01, 0.0],
    "LENSMODEL_STEREOGRAPHIC": [],
    "LENSMODEL_PINHOLE": [],
}
MARGIN_SQUARES = 2  # board margin beyond the outer inner corners (1 square + 1 white border)


def truth_model(lensmodel: str, imagersize: tuple[int, int]) -> mrcal.cameramodel:
    """A known camera: fx = fy = 0.8 w (0.45 w for STEREOGRAPHIC: a wide
    lens), principal point 1 % off centre, distortion from _DISTORTION.
    imagersize: (width, height) px."""
    w, h = imagersize
    f = (0.45 if lensmodel == "LENSMODEL_STEREOGRAPHIC" else 0.8) * w
    core = [f, f * 1.001, (w - 1) / 2 + 0.01 * w, (h - 1) / 2 - 0.01 * h]
    intr = np.array(core + _DISTORTION[lensmodel], dtype=np.float64)
    return mrcal.cameramodel(intrinsics=(lensmodel, intr), imagersize=(w, h), rt_cam_ref=np.zeros(6))


def camera_model(lensmodel: str, imagersize: tuple[int, int], f_px: float, *,
                 centre_offset: tuple[float, float] = (0.0, 0.0),
                 distortion: list[float] | None = None) -> mrcal.cameramodel:
    """A known camera with a chosen focal length and principal point.

    f_px: fx = fy (pixels); centre_offset: (cx, cy) minus the image centre
    as fractions of (width, height); distortion: mrcal's parameters after
    fx fy cx cy (default: none)."""
    w, h = imagersize
    n = mrcal.lensmodel_num_params(lensmodel) - 4
    d = list(distortion or []) + [0.0] * n
    core = [f_px, f_px, (w - 1) / 2 + centre_offset[0] * w, (h - 1) / 2 + centre_offset[1] * h]
    return mrcal.cameramodel(intrinsics=(lensmodel, np.array(core + d[:n], dtype=np.float64)),
                             imagersize=(w, h), rt_cam_ref=np.zeros(6))


def _seeded(seed: int):
    """Context manager: run with numpy's global RNG seeded (mrcal's
    synthesize_board_observations draws from it), restoring it afterwards."""

    class _Ctx:
        def __enter__(self):
            self.state = np.random.get_state()
            np.random.seed(seed)

        def __exit__(self, *exc):
            np.random.set_state(self.state)

    return _Ctx()


def board_poses(
    model: mrcal.cameramodel,
    board: BoardSpec,
    n_views: int,
    seed: int = 0,
    *,
    distance_m: float | None = None,
    tilt_deg: float = 35.0,
    margin_squares: int = MARGIN_SQUARES,
) -> np.ndarray:
    """Random board poses with the whole board (margin included) in view.

    distance_m: nominal camera-to-board distance; default so the board spans
                ~55 % of the image width.
    tilt_deg: uniform tilt noise radius about x and y (roll: a third of it).
    Returns rt_cam_board (n_views, 6): rvec, t (metres) mapping canonical
    board coordinates (calib.boards) into the camera frame.
    """
    w, _h = model.imagersize()
    fx = model.intrinsics()[1][0]
    width_m = (board.cols - 1 + 2 * margin_squares) * board.square_m
    if distance_m is None:
        distance_m = fx * width_m / (0.55 * w)
    big_w = board.cols + 2 * margin_squares
    big_h = board.rows + 2 * margin_squares
    t = np.radians(tilt_deg)
    with _seeded(seed):
        _q, Rt_cam_big = mrcal.synthesize_board_observations(
            [model],
            object_width_n=big_w,
            object_height_n=big_h,
            object_spacing=board.square_m,
            calobject_warp=None,
            rt_ref_boardcenter=np.array([0, 0, 0, 0, 0, distance_m]),
            rt_ref_boardcenter__noiseradius=np.array(
                [t, t, t / 3, 0.6 * width_m, 0.45 * width_m, 0.3 * distance_m]
            ),
            Nframes=n_views,
            which="all-cameras-must-see-full-board",
        )
    # the big grid's point (margin, margin) is the board's corner (0, 0)
    Rt_big_board = mrcal.identity_Rt()
    Rt_big_board[3, :] = (margin_squares * board.square_m, margin_squares * board.square_m, 0)
    return mrcal.rt_from_Rt(mrcal.compose_Rt(Rt_cam_big, Rt_big_board))


def project_corners(model: mrcal.cameramodel, board: BoardSpec, rt_cam_board: np.ndarray,
                    calobject_warp: np.ndarray | None = None) -> np.ndarray:
    """Exact pixel projections (..., N, 2) of the board's inner corners
    (canonical order) for poses rt_cam_board (..., 6)."""
    pts = mrcal.ref_calibration_object(board.cols, board.rows, board.square_m,
                                       calobject_warp=calobject_warp).reshape(-1, 3)
    p = mrcal.transform_point_rt(rt_cam_board[..., None, :], pts)
    return mrcal.project(p, *model.intrinsics())


def synthetic_views(
    model: mrcal.cameramodel,
    board: BoardSpec,
    n_views: int,
    seed: int = 0,
    *,
    noise_px: float = 0.3,
    calobject_warp: np.ndarray | None = None,
    **pose_kw,
) -> tuple[list[ViewObservation], np.ndarray]:
    """Noisy corner observations of random board poses (no images).

    noise_px: stdev of the isotropic Gaussian noise added to each coordinate.
    calobject_warp: (2,) board flex in metres (mrcal's definition) or None.
    Returns (views named "synthetic-NNN.png", rt_cam_board (n_views, 6)).
    """
    rt = board_poses(model, board, n_views, seed, **pose_kw)
    q = project_corners(model, board, rt, calobject_warp)
    rng = np.random.default_rng(seed + 1)
    q = q + rng.normal(0.0, noise_px, q.shape)
    wh = (int(model.imagersize()[0]), int(model.imagersize()[1]))
    views = [ViewObservation(f"synthetic-{i:03d}.png", wh, q[i], None, "synthetic") for i in range(n_views)]
    return views, rt


def _interp_matrix(n_out: int, step: int, n_nodes: int) -> np.ndarray:
    """(n_out, n_nodes) linear-interpolation weights: output pixel x from
    nodes at x_k = k*step - step (one node before pixel 0)."""
    x = np.arange(n_out) / step + 1.0
    k0 = np.floor(x).astype(int)
    f = x - k0
    W = np.zeros((n_out, n_nodes))
    W[np.arange(n_out), k0] = 1 - f
    W[np.arange(n_out), np.minimum(k0 + 1, n_nodes - 1)] += f
    return W


def ray_grid(model: mrcal.cameramodel, step: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel ray (x/z, y/z) for every pixel (H, W), each float64, from
    mrcal.unproject on a node grid every ``step`` px, bilinearly interpolated
    (the lens maps are smooth: interpolation error << 0.001 px)."""
    w, h = (int(v) for v in model.imagersize())
    nx, ny = w // step + 3, h // step + 3
    gx = np.arange(nx) * step - step
    gy = np.arange(ny) * step - step
    q = np.stack(np.meshgrid(gx, gy), axis=-1).astype(np.float64)
    v = mrcal.unproject(q, *model.intrinsics())
    a, b = v[..., 0] / v[..., 2], v[..., 1] / v[..., 2]
    Wx = _interp_matrix(w, step, nx)
    Wy = _interp_matrix(h, step, ny)
    return Wy @ a @ Wx.T, Wy @ b @ Wx.T


BOX_PAD_PX = 8  # beyond the outline's box the anti-aliased edges are exactly 0 (they span +-0.5 px)
GRAZING_COS = 0.35  # |cos| of the angle between a pixel's ray and the board's normal: 69.5 degrees


def board_box(model: mrcal.cameramodel, board: BoardSpec, rt_cam_board: np.ndarray,
               shape: tuple[int, ...], rays: tuple[np.ndarray, np.ndarray]) -> tuple[int, int, int, int] | None:
    """(y0, y1, x0, x1) of the pixels the board (with its one-square white
    border) can cover, from its outline projected (64 points per side) and
    padded; None (render the whole frame) when part of the outline is behind
    the camera, does not project or falls outside the frame, or when some
    pixel sees the board's plane at a grazing angle (over GRAZING_COS: the
    anti-aliasing, one pixel's footprint wide, then reaches far past the
    board near the plane's horizon)."""
    a, b = rays[0][::16, ::16], rays[1][::16, ::16]
    n = mrcal.R_from_r(rt_cam_board[:3])[:, 2]
    if np.min(np.abs(n[0] * a + n[1] * b + n[2]) / np.sqrt(a * a + b * b + 1.0)) < GRAZING_COS:
        return None
    sq = board.square_m
    x0, x1, y0, y1 = -2 * sq, (board.cols + 1) * sq, -2 * sq, (board.rows + 1) * sq
    t = np.linspace(0.0, 1.0, 64)
    edge = [np.stack((x0 + (x1 - x0) * t, np.full_like(t, y)), -1) for y in (y0, y1)]
    edge += [np.stack((np.full_like(t, x), y0 + (y1 - y0) * t), -1) for x in (x0, x1)]
    outline = np.concatenate([np.concatenate((e, np.zeros((len(e), 1))), -1) for e in edge])
    p = mrcal.transform_point_rt(rt_cam_board, outline)
    if not np.all(p[:, 2] > 1e-6):
        return None
    with np.errstate(all="ignore"):
        q = mrcal.project(p, *model.intrinsics())
    if not np.all(np.isfinite(q)):
        return None
    h, w = shape
    xa, xb = int(np.floor(q[:, 0].min())) - BOX_PAD_PX, int(np.ceil(q[:, 0].max())) + BOX_PAD_PX + 1
    ya, yb = int(np.floor(q[:, 1].min())) - BOX_PAD_PX, int(np.ceil(q[:, 1].max())) + BOX_PAD_PX + 1
    if xa < 0 or ya < 0 or xb > w or yb > h:
        # a board crossing the frame's edge: rays near and past the edge may
        # meet its plane where the lens polynomial folds, which the projected
        # outline does not bound
        return None
    return ya, yb, xa, xb


def _smooth_edge(d_px: np.ndarray) -> np.ndarray:
    """Fraction of a 1-px box on the positive side of an edge at signed
    distance d_px (px)."""
    return np.clip(0.5 + d_px, 0.0, 1.0)


def render_view(
    model: mrcal.cameramodel,
    board: BoardSpec,
    rt_cam_board: np.ndarray,
    seed: int = 0,
    *,
    rays: tuple[np.ndarray, np.ndarray] | None = None,
    blur_sigma_px: float = 0.7,
    noise_grey: float = 2.0,
    dark: float = 35.0,
    light: float = 215.0,
    background: float = 90.0,
    crop: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Render a grey image of a flat chessboard seen by ``model``.

    rt_cam_board: (6,) board pose (canonical board coords -> camera, metres).
    rays: precomputed ray_grid(model) to share between views.
    The board has (cols+1) x (rows+1) squares and a one-square white border;
    edges are box-filter anti-aliased from the local board-to-pixel scale,
    then Gaussian-blurred (blur_sigma_px) with Gaussian noise (noise_grey).
    crop: compute only the pixels of the board's bounding box (its outline
    projected, +BOX_PAD_PX; the whole frame when the board is not wholly in
    the frame); the result is the same, ~3x faster on the demo's images.
    Returns (uint8 (H, W) image, true inner-corner pixels (N, 2) canonical).
    """
    a, b = rays if rays is not None else ray_grid(model)
    full_shape = a.shape
    box = board_box(model, board, rt_cam_board, full_shape, (a, b)) if crop else None
    if box is not None:
        # every pixel outside the board's box is exactly the background: only
        # the box is computed (the image is the same, bit for bit: tests)
        ya, yb, xa, xb = box
        a, b = a[ya:yb, xa:xb], b[ya:yb, xa:xb]
    R = mrcal.R_from_r(rt_cam_board[:3])
    t = rt_cam_board[3:]
    n = R[:, 2]
    # ray (a, b, 1) * s hits the plane n . p = n . t
    s = (n @ t) / (n[0] * a + n[1] * b + n[2])
    px, py, pz = s * a - t[0], s * b - t[1], s - t[2]
    u = R[0, 0] * px + R[1, 0] * py + R[2, 0] * pz  # board x, metres
    v = R[0, 1] * px + R[1, 1] * py + R[2, 1] * pz  # board y, metres
    del px, py, pz
    behind = s <= 0
    sq = board.square_m

    def grad_norm(f: np.ndarray) -> np.ndarray:
        gy, gx = np.gradient(f)
        return np.hypot(gx, gy) + 1e-15

    gu, gv = grad_norm(u), grad_norm(v)
    # checker: sign changes on every line u = k*sq (and v = k*sq)
    ru = u - sq * np.round(u / sq)
    rv = v - sq * np.round(v / sq)
    su = np.sign(np.sin(np.pi * u / sq)) * np.clip(2 * np.abs(ru) / gu, 0, 1)
    sv = np.sign(np.sin(np.pi * v / sq)) * np.clip(2 * np.abs(rv) / gv, 0, 1)
    checker = 0.5 - 0.5 * su * sv  # 1 = light; square (0,0) (u, v in (0, sq)) is dark
    # squares region, then white border, then background
    x0, x1 = -sq, board.cols * sq
    y0, y1 = -sq, board.rows * sq
    in_sq = (_smooth_edge((u - x0) / gu) * _smooth_edge((x1 - u) / gu)
             * _smooth_edge((v - y0) / gv) * _smooth_edge((y1 - v) / gv))
    m = sq  # white border width
    in_board = (_smooth_edge((u - x0 + m) / gu) * _smooth_edge((x1 + m - u) / gu)
                * _smooth_edge((v - y0 + m) / gv) * _smooth_edge((y1 + m - v) / gv))
    board_val = in_sq * (dark + (light - dark) * checker) + (1 - in_sq) * light
    img = in_board * board_val + (1 - in_board) * background
    img[behind] = background
    if box is not None:
        whole = np.full(full_shape, background, dtype=img.dtype)
        whole[ya:yb, xa:xb] = img
        img = whole
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    rng = np.random.default_rng(seed)
    img = img + rng.normal(0.0, noise_grey, img.shape)
    image = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return image, project_corners(model, board, rt_cam_board)


def render_views(
    model: mrcal.cameramodel,
    board: BoardSpec,
    n_views: int,
    seed: int = 0,
    **render_kw,
) -> tuple[list[tuple[str, np.ndarray]], np.ndarray, np.ndarray]:
    """Render n_views images at board_poses(model, board, n_views, seed).

    Returns ([(name, uint8 (H, W))], true corners (n_views, N, 2) px,
    rt_cam_board (n_views, 6)).
    """
    rt = board_poses(model, board, n_views, seed)
    rays = ray_grid(model)
    images, truth = [], []
    for i in range(n_views):
        img, q = render_view(model, board, rt[i], seed + 1000 + i, rays=rays, **render_kw)
        images.append((f"render-{i:03d}.png", img))
        truth.append(q)
    return images, np.array(truth), rt

"""OpenCV fisheye (Kannala-Brandt) calibration for the OpenCV backend.

Convention: ``lensmodel = "OPENCV_FISHEYE"`` (backend "opencv" only) selects
``cv2.fisheye``: the equidistant/Kannala-Brandt model with 4 coefficients,

    theta   = atan2(sqrt(x^2 + y^2), z)
    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    u = fx * theta_d * x / sqrt(x^2+y^2) + cx,  v = fy * theta_d * y / sqrt(x^2+y^2) + cy

(skew fixed at 0). mrcal has no such lens model, so a CameraSolution of
this model carries:

- ``lensmodel = "OPENCV_FISHEYE"``, ``intrinsics = [fx, fy, cx, cy, k1..k4]``
  (the native numbers: what ROS "equidistant" / Kalibr "equidistant" /
  OpenCV fisheye consumers need);
- ``model``: an mrcal.cameramodel LENSMODEL_OPENCV8 *approximation* fitted to
  the Kannala-Brandt projection over the observed field of view (for mrcal
  tools, rectification and the .cameramodel download); the fit error and
  the fitted angular range are in ``extra["mrcal_approximation"]``, and
  the exports say so.

For mrcal's own wide-lens fits use backend "mrcal" with LENSMODEL_OPENCV8
or a LENSMODEL_SPLINED_STEREOGRAPHIC_* model instead.
"""
from __future__ import annotations

from typing import Any

import cv2
import mrcal
import numpy as np

from calib.boards import BoardSpec
from calib.errors import SolveError
from calib.mono.common import usable_views
from calib.mono.opencv_solve import solution_from_projections
from calib.types import CameraSolution, ViewObservation

FISHEYE_LENSMODEL = "OPENCV_FISHEYE"
APPROX_LENSMODEL = "LENSMODEL_OPENCV8"
# OPENCV8 projects x/z: it cannot hold rays at/after 90 degrees off-axis
APPROX_MAX_THETA_DEG = 85.0
FLAGS = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10)


def is_fisheye(lensmodel: str) -> bool:
    return lensmodel == FISHEYE_LENSMODEL


def kb_project(p: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """Kannala-Brandt projection. p: (..., 3) camera-frame points;
    intrinsics (8,) fx fy cx cy k1..k4. Returns (..., 2) pixels."""
    fx, fy, cx, cy, k1, k2, k3, k4 = intrinsics
    rxy = np.hypot(p[..., 0], p[..., 1])
    th = np.arctan2(rxy, p[..., 2])
    th2 = th * th
    thd = th * (1 + th2 * (k1 + th2 * (k2 + th2 * (k3 + th2 * k4))))
    s = np.where(rxy > 1e-12, thd / np.maximum(rxy, 1e-12), 1.0 / np.maximum(p[..., 2], 1e-12))
    return np.stack((fx * s * p[..., 0] + cx, fy * s * p[..., 1] + cy), axis=-1)


def kb_unproject(q: np.ndarray, intrinsics: np.ndarray, iterations: int = 30) -> np.ndarray:
    """Inverse of :func:`kb_project`. q: (..., 2) pixels; returns (..., 3)
    unit vectors (theta from theta_d by Newton's method; NaN where the
    distortion polynomial is not invertible)."""
    fx, fy, cx, cy, k1, k2, k3, k4 = (float(x) for x in intrinsics)
    q = np.asarray(q, dtype=np.float64)
    xd, yd = (q[..., 0] - cx) / fx, (q[..., 1] - cy) / fy
    thd = np.hypot(xd, yd)
    th = thd.copy()
    for _ in range(iterations):
        th2 = th * th
        f = th * (1 + th2 * (k1 + th2 * (k2 + th2 * (k3 + th2 * k4)))) - thd
        df = 1 + th2 * (3 * k1 + th2 * (5 * k2 + th2 * (7 * k3 + th2 * 9 * k4)))
        th = th - f / np.where(np.abs(df) > 1e-12, df, 1e-12)
    phi = np.arctan2(yd, xd)
    v = np.stack((np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)), axis=-1)
    th2 = th * th
    bad = np.abs(th * (1 + th2 * (k1 + th2 * (k2 + th2 * (k3 + th2 * k4)))) - thd) > 1e-9 * np.maximum(1.0, thd)
    v[bad] = np.nan
    return v


def fit_mrcal_approximation(
    intrinsics: np.ndarray, imagersize: tuple[int, int], max_theta_rad: float
) -> tuple[mrcal.cameramodel, dict[str, Any]]:
    """Fit LENSMODEL_OPENCV8 to a Kannala-Brandt projection on rays up to
    ``max_theta_rad`` off-axis (capped at APPROX_MAX_THETA_DEG).

    Returns (cameramodel, {"lensmodel", "fit_rms_px", "fit_max_px",
    "max_theta_deg"}).
    """
    from scipy.optimize import least_squares  # imported where used: scipy.optimize is slow to import
    th_max = min(max_theta_rad, np.radians(APPROX_MAX_THETA_DEG))
    th, ph = np.meshgrid(np.linspace(0, th_max, 30), np.linspace(0, 2 * np.pi, 48, endpoint=False))
    v = np.stack((np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)), axis=-1).reshape(-1, 3)
    q_ref = kb_project(v, intrinsics)
    x0 = np.concatenate((intrinsics[:4], np.zeros(8)))

    def f(x: np.ndarray) -> np.ndarray:
        return (mrcal.project(v, APPROX_LENSMODEL, x) - q_ref).ravel()

    def jac(x: np.ndarray) -> np.ndarray:
        _, _, dq_di = mrcal.project(v, APPROX_LENSMODEL, x, get_gradients=True)
        return dq_di.reshape(-1, x.size)

    sol = least_squares(f, x0, jac=jac, method="lm", max_nfev=2000)
    err = sol.fun.reshape(-1, 2)
    e = np.linalg.norm(err, axis=1)
    model = mrcal.cameramodel(
        intrinsics=(APPROX_LENSMODEL, sol.x), imagersize=imagersize, rt_cam_ref=np.zeros(6)
    )
    return model, {
        "lensmodel": APPROX_LENSMODEL,
        "fit_rms_px": float(np.sqrt(np.mean(e * e))),
        "fit_max_px": float(e.max()),
        "max_theta_deg": float(np.degrees(th_max)),
    }


def calibrate_fisheye(
    observations: list[ViewObservation], board: BoardSpec, imagersize: tuple[int, int]
) -> CameraSolution:
    """Calibrate one camera with cv2.fisheye.calibrate (Kannala-Brandt).

    observations: views (unusable ones and NaN corners skipped).
    imagersize: (width, height) px.
    Returns a CameraSolution (lensmodel "OPENCV_FISHEYE"; see module doc).
    Raises TooFewViewsError, SolveError.
    """
    views = usable_views(observations, min_corners=6)
    obj_all = board.object_points()
    obj = [obj_all[v.seen].reshape(-1, 1, 3).astype(np.float64) for v in views]
    img = [v.corners_px[v.seen].reshape(-1, 1, 2).astype(np.float64) for v in views]
    w, h = int(imagersize[0]), int(imagersize[1])
    # cv2.fisheye's own initialisation first; when it fails ("too few image
    # points can be undistorted") retry from an equidistant focal-length
    # guess f = r / theta (180 degrees across the short side; 0.7x, 1.4x).
    # Views more than ~90 degrees off-axis (circular fisheyes) defeat
    # cv2.fisheye altogether: use backend mrcal with a splined model there.
    last: Exception | None = None
    for scale in (None, 1.0, 0.7, 1.4):
        if scale is None:
            K0, flags = None, FLAGS
        else:
            f0 = scale * min(w, h) / np.pi
            K0 = np.array([[f0, 0, (w - 1) / 2], [0, f0, (h - 1) / 2], [0, 0, 1.0]])
            flags = FLAGS | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
        try:
            _rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
                # K=None is how the binding asks for its own initialisation; the stub wants a matrix
                obj, img, (w, h), K0, np.zeros((4, 1)), flags=flags, criteria=CRITERIA,  # type: ignore[arg-type]
            )
            break
        except cv2.error as e:
            last = e
    else:
        raise SolveError(f"cv2.fisheye.calibrate failed: {last}") from last
    intr = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *np.ravel(D)[:4]], dtype=np.float64)
    if not np.all(np.isfinite(intr)):
        raise SolveError("cv2.fisheye.calibrate diverged (non-finite intrinsics)")
    poses = [np.concatenate((np.ravel(rv), np.ravel(tv))).astype(np.float64) for rv, tv in zip(rvecs, tvecs, strict=False)]
    points = [mrcal.transform_point_rt(rt, obj_all) for rt in poses]
    max_theta = max(float(np.arctan2(np.hypot(p[:, 0], p[:, 1]), p[:, 2]).max()) for p in points)
    model, approx = fit_mrcal_approximation(intr, (w, h), max_theta)
    return solution_from_projections(
        views, board, [kb_project(p, intr) for p in points], poses, FISHEYE_LENSMODEL, intr, (w, h), model,
        extra={"opencv_rms_px": float(_rms), "mrcal_approximation": approx, "K": K.tolist(), "D": np.ravel(D).tolist()},
    )


# cv2.fisheye initialises each view's pose from its corners undistorted onto
# the z = 1 plane, which cannot hold rays at or beyond 90 degrees off-axis
MAX_INIT_THETA_DEG = 88.0


def fit_kb_to_rays(p: np.ndarray, q: np.ndarray, core: np.ndarray) -> np.ndarray:
    """Kannala-Brandt intrinsics (8,) fitted to pixels q (M, 2) of rays p
    (M, 3), starting from core (fx, fy, cx, cy) and k = 0."""
    from scipy.optimize import least_squares  # imported where used: scipy.optimize is slow to import
    x0 = np.concatenate((np.asarray(core, dtype=np.float64)[:4], np.zeros(4)))
    sol = least_squares(lambda x: (kb_project(p, x) - q).ravel(), x0, method="lm", max_nfev=2000)
    return sol.x


def calibrate_fisheye_from_mrcal(
    observations: list[ViewObservation], board: BoardSpec, imagersize: tuple[int, int]
) -> CameraSolution:
    """cv2.fisheye.calibrate initialised from an mrcal solve, for when its own
    initialisation fails (it does on fisheyes that see beyond 180 deg).

    An mrcal LENSMODEL_OPENCV8 solve of the views gives board poses and a
    projection; Kannala-Brandt intrinsics fitted to it seed cv2.fisheye
    (CALIB_USE_INTRINSIC_GUESS). If that still fails, the views with corners
    beyond MAX_INIT_THETA_DEG off-axis (by the mrcal poses) are left out,
    named in extra["views_left_out"]. Raises SolveError saying why when
    cv2.fisheye cannot be used at all.
    """
    from calib.mono.mrcal_solve import calibrate_mrcal

    views = usable_views(observations, min_corners=6)
    w, h = int(imagersize[0]), int(imagersize[1])
    m = calibrate_mrcal(views, board, APPROX_LENSMODEL, (w, h))
    obj_all = board.object_points()
    rays, pix, theta_max = [], [], {}
    for v in views:
        p = mrcal.transform_point_rt(m.rt_cam_board[v.name], obj_all[v.seen])
        th = np.degrees(np.arctan2(np.hypot(p[:, 0], p[:, 1]), p[:, 2]))
        theta_max[v.name] = float(th.max())
        ok = th < 85.0  # where the OPENCV8 fit is monotone
        rays.append(p[ok])
        pix.append(v.corners_px[v.seen][ok])
    intr0 = fit_kb_to_rays(np.concatenate(rays), np.concatenate(pix), m.intrinsics[:4])
    K0 = np.array([[intr0[0], 0, intr0[2]], [0, intr0[1], intr0[3]], [0, 0, 1.0]])
    D0 = intr0[4:].reshape(4, 1)
    left_out: list[dict[str, str]] = []
    last: Exception | None = None
    for subset in (views, [v for v in views if theta_max[v.name] < MAX_INIT_THETA_DEG]):
        if len(subset) < 3:
            break
        obj = [obj_all[v.seen].reshape(-1, 1, 3).astype(np.float64) for v in subset]
        img = [v.corners_px[v.seen].reshape(-1, 1, 2).astype(np.float64) for v in subset]
        try:
            _rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
                obj, img, (w, h), K0.copy(), D0.copy(), flags=FLAGS | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS,
                criteria=CRITERIA,
            )
        except cv2.error as e:
            last = e
            continue
        names = {v.name for v in subset}
        left_out = [{"image": v.name, "reason": f"corners {theta_max[v.name]:.0f} deg off-axis: cv2.fisheye "
                     "cannot initialise a view beyond 90 deg"} for v in views if v.name not in names]
        views = subset
        break
    else:
        far = sum(t >= MAX_INIT_THETA_DEG for t in theta_max.values())
        raise SolveError(
            f"cv2.fisheye.calibrate failed even from an mrcal initialisation ({last}); {far} view(s) have "
            f"corners beyond {MAX_INIT_THETA_DEG:g} deg off-axis, which cv2.fisheye cannot undistort: use backend "
            "mrcal with LENSMODEL_SPLINED_STEREOGRAPHIC_* for this lens"
        ) from last
    intr = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *np.ravel(D)[:4]], dtype=np.float64)
    if not np.all(np.isfinite(intr)):
        raise SolveError("cv2.fisheye.calibrate diverged (non-finite intrinsics) from the mrcal initialisation")
    poses = [np.concatenate((np.ravel(rv), np.ravel(tv))).astype(np.float64) for rv, tv in zip(rvecs, tvecs, strict=False)]
    points = [mrcal.transform_point_rt(rt, obj_all) for rt in poses]
    max_theta = max(float(np.arctan2(np.hypot(p[:, 0], p[:, 1]), p[:, 2]).max()) for p in points)
    model, approx = fit_mrcal_approximation(intr, (w, h), max_theta)
    return solution_from_projections(
        views, board, [kb_project(p, intr) for p in points], poses, FISHEYE_LENSMODEL, intr, (w, h), model,
        extra={"opencv_rms_px": float(_rms), "mrcal_approximation": approx, "K": K.tolist(), "D": np.ravel(D).tolist(),
               "initialised_from": "mrcal LENSMODEL_OPENCV8 solve", "views_left_out": left_out},
    )

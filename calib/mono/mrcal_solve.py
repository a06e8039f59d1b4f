"""The mrcal calibration backend (default): the flow of mrcal-calibrate-cameras.

Stages, as in mrcal-calibrate-cameras' ``solve_initial`` and main body:

1. seed: ``mrcal.seed_stereographic`` (LENSMODEL_STEREOGRAPHIC core from a
   focal-length estimate, board poses from per-view PnP);
2. optimise geometry only, then geometry + the stereographic core;
3. expand the intrinsics to the requested model (tiny deterministic
   distortion values, rational terms of OPENCV8 pushed to ~0; the core of a
   splined model is locked) and optimise everything but the board warp, with
   outlier rejection and regularisation;
4. final: also optimise ``calobject_warp`` (the board's flex), outlier
   rejection and regularisation on.

The building blocks work for any number of cameras observing one board, so
the stereo solver (calib/stereo.py) reuses them:

- :func:`observations_array` turns ViewObservations into mrcal's
  (Nobs, rows, cols, 3) (x, y, weight) array (missing corners: weight -1);
- :func:`solve_board_problem` seeds and solves an N-camera problem given the
  stacked observations and ``indices_frame_camera`` (Nobs, 2) int32 rows
  (iframe, icam), sorted by frame, then camera; it returns the
  optimization_inputs dict (solved in place) and the final stats;
- :func:`models_from_inputs` makes one mrcal.cameramodel per camera, each
  carrying the optimization_inputs (so mrcal.projection_uncertainty works);
- :func:`view_results` computes per-view residuals/outliers/poses.

:func:`calibrate_mrcal` is the mono entry point.
"""
from __future__ import annotations

import re
from typing import Any

import cv2
import mrcal
import numpy as np

from calib.boards import BoardSpec
from calib.errors import ConfigError, SolveError
from calib.mono.common import rms, usable_views
from calib.types import CameraSolution, ViewObservation


def check_lensmodel(lensmodel: str) -> None:
    """Raise ConfigError unless mrcal knows ``lensmodel``."""
    try:
        mrcal.lensmodel_num_params(lensmodel)
    except RuntimeError:  # mrcal's answer to a name it does not know
        raise ConfigError(f"unknown lens model {lensmodel!r}") from None


def observations_array(views: list[ViewObservation], board: BoardSpec) -> np.ndarray:
    """Stack usable views into mrcal's board-observation array.

    Returns (Nviews, rows, cols, 3) float64: (x, y, weight) per corner in the
    canonical order; weight 1 for seen corners, -1 (and x = y = -1) for
    corners not seen.
    """
    obs = -np.ones((len(views), board.rows, board.cols, 3))
    for i, v in enumerate(views):
        c = v.corners_px.reshape(board.rows, board.cols, 2)
        seen = np.isfinite(c[..., 0]) & np.isfinite(c[..., 1])
        obs[i, seen, :2] = c[seen]
        obs[i, seen, 2] = 1.0
    return obs


def estimate_focal_px(observations: np.ndarray, board: BoardSpec, imagersize: tuple[int, int]) -> float:
    """Rough focal length (pixels) from a pinhole closed-form fit
    (cv2.initCameraMatrix2D) over the views; only seeds the solve.

    observations: (Nviews, rows, cols, 3) as observations_array returns.
    """
    obj = board.object_points().astype(np.float32)
    op, ip = [], []
    for o in observations:
        m = o[..., 2].ravel() > 0
        if m.sum() >= 4:
            op.append(obj[m])
            ip.append(o[..., :2].reshape(-1, 2)[m].astype(np.float32))
    w, h = imagersize
    try:
        K = cv2.initCameraMatrix2D(op, ip, (int(w), int(h)), 1.0)
        f = float(0.5 * (K[0, 0] + K[1, 1]))
    except cv2.error:
        f = float("nan")
    if not (np.isfinite(f) and 0.05 * w < f < 50 * w):
        f = 0.8 * w  # ~64 degree horizontal field of view
    return f


def _expand_intrinsics(lensmodel: str, core: np.ndarray, seed: int = 0) -> np.ndarray:
    """(Ncameras, 4) stereographic core -> (Ncameras, Nparams) for lensmodel.

    As mrcal-calibrate-cameras: the new distortion parameters get tiny values
    (+-1e-6; OPENCV8's rational terms 1e-9) so the optimiser starts off the
    singular point; here they come from a seeded generator.
    """
    n_new = mrcal.lensmodel_num_params(lensmodel) - core.shape[-1]
    rng = np.random.default_rng(seed)
    new = (rng.random((core.shape[0], n_new)) - 0.5) * 2e-6
    m = re.search("OPENCV([0-9]+)", lensmodel)
    if m and int(m.group(1)) >= 8:
        new[..., 5:8] *= 1e-3
    return np.concatenate((core, new), axis=-1)


def solve_board_problem(
    observations: np.ndarray,
    indices_frame_camera: np.ndarray,
    imagersizes: np.ndarray,
    lensmodel: str,
    object_spacing: float,
    focal_estimate_px: float | list[float],
    *,
    imagepaths: list[str] | None = None,
    optimize_calobject_warp: bool = True,
    outlier_rejection: bool = True,
    seed: int = 0,
    seed_state: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Seed and solve an N-camera board calibration (stationary cameras, one
    moving board), following mrcal-calibrate-cameras.

    observations: (Nobs, rows, cols, 3) (x, y, weight); weight < 0 = ignore.
                  Modified in place: outliers get weight -1 (mrcal does this).
    indices_frame_camera: (Nobs, 2) int32 (iframe, icam), frames 0..Nframes-1
                  contiguous, sorted by frame then camera; camera 0 defines
                  the reference frame.
    imagersizes: (Ncameras, 2) int32 (width, height).
    focal_estimate_px: scalar or per-camera rough focal length, pixels.
    seed_state: instead of the stereographic seed, start the full-model
                stage from {"intrinsics": (Ncameras, Nparams) for lensmodel,
                "rt_cam_ref": (Ncameras-1, 6), "rt_ref_frame": (Nframes, 6)}
                (re-seeding from solutions already known, e.g. mono ones).
    Returns (optimization_inputs, stats): the inputs dict of the final
    mrcal.optimize call (intrinsics, rt_cam_ref (Ncameras-1, 6),
    rt_ref_frame (Nframes, 6), calobject_warp (2,), ... solved), and that
    call's stats (rms_reproj_error__pixels, x, Noutliers_board, ...).
    Raises SolveError if mrcal fails.
    """
    indices_frame_camera = np.ascontiguousarray(indices_frame_camera, dtype=np.int32)
    imagersizes = np.ascontiguousarray(imagersizes, dtype=np.int32)
    icce = np.ascontiguousarray(
        np.column_stack((indices_frame_camera, indices_frame_camera[:, 1] - 1)), dtype=np.int32
    )
    check_lensmodel(lensmodel)
    try:
        if seed_state is not None:
            core = None
            rt_cam_ref = np.array(seed_state["rt_cam_ref"], dtype=np.float64).reshape(-1, 6)
            rt_ref_frame = np.array(seed_state["rt_ref_frame"], dtype=np.float64).reshape(-1, 6)
        else:
            core, rt_cam_ref, rt_ref_frame = mrcal.seed_stereographic(
                imagersizes=imagersizes,
                focal_estimate=focal_estimate_px,
                indices_frame_camera=indices_frame_camera,
                observations=observations,
                object_spacing=object_spacing,
            )
        common = dict(
            rt_cam_ref=rt_cam_ref,
            rt_ref_frame=rt_ref_frame,
            observations_board=observations,
            indices_frame_camintrinsics_camextrinsics=icce,
            imagersizes=imagersizes,
            calibration_object_spacing=object_spacing,
            verbose=False,
        )
        for do_core in (False, True) if core is not None else ():  # geometry only, then + stereographic core
            mrcal.optimize(
                intrinsics=core,
                lensmodel="LENSMODEL_STEREOGRAPHIC",
                do_optimize_intrinsics_core=do_core,
                do_optimize_intrinsics_distortions=False,
                do_optimize_calobject_warp=False,
                do_apply_outlier_rejection=False,
                do_apply_regularization=False,
                **common,
            )
        intrinsics = (_expand_intrinsics(lensmodel, core, seed) if core is not None
                      else np.array(seed_state["intrinsics"], dtype=np.float64))  # type: ignore[index]
        inputs: dict[str, Any] = dict(
            intrinsics=intrinsics,
            points=None,
            observations_point=None,
            indices_point_camintrinsics_camextrinsics=None,
            lensmodel=lensmodel,
            calobject_warp=None,
            # a splined model's core is redundant with its knots: keep it fixed
            do_optimize_intrinsics_core=not lensmodel.startswith("LENSMODEL_SPLINED_STEREOGRAPHIC_"),
            do_optimize_intrinsics_distortions=True,
            do_optimize_extrinsics=True,
            do_optimize_frames=True,
            do_optimize_calobject_warp=False,
            do_apply_outlier_rejection=outlier_rejection,
            do_apply_regularization=True,
            imagepaths=imagepaths,
            **common,
        )
        mrcal.optimize(**inputs)
        if optimize_calobject_warp:
            inputs["calobject_warp"] = np.zeros((2,))
            inputs["do_optimize_calobject_warp"] = True
        stats = mrcal.optimize(**inputs)
    except Exception as e:  # mrcal raises bare Exception
        raise SolveError(f"mrcal solve failed: {e}") from e
    if not np.all(np.isfinite(inputs["intrinsics"])):
        raise SolveError("mrcal solve diverged (non-finite intrinsics)")
    return inputs, stats


def models_from_inputs(inputs: dict[str, Any]) -> list[mrcal.cameramodel]:
    """One mrcal.cameramodel per camera, each carrying ``inputs`` as its
    optimization_inputs (mrcal.projection_uncertainty works on them)."""
    return [
        mrcal.cameramodel(optimization_inputs=inputs, icam_intrinsics=i)
        for i in range(len(inputs["intrinsics"]))
    ]


def rt_cam_frame(inputs: dict[str, Any], iobs: int) -> np.ndarray:
    """(6,) rt pose of the board of observation ``iobs`` in its camera."""
    iframe, _icam_i, icam_e = inputs["indices_frame_camintrinsics_camextrinsics"][iobs]
    rt_rf = inputs["rt_ref_frame"][iframe]
    if icam_e < 0:
        return np.array(rt_rf, dtype=np.float64)
    return mrcal.compose_rt(inputs["rt_cam_ref"][icam_e], rt_rf)


def view_results(
    inputs: dict[str, Any],
    weights_before: np.ndarray,
    board: BoardSpec,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals, outlier flags and poses of every observation of a solve.

    weights_before: (Nobs, rows, cols) weights before solving (outlier
                    rejection sets rejected ones to -1 in place).
    Returns (residuals (Nobs, N, 2) observed - projected px, NaN where not
    seen; outliers (Nobs, N) bool; rt_cam_board (Nobs, 6)).
    """
    obs = inputs["observations_board"]
    nobs = obs.shape[0]
    warp = inputs.get("calobject_warp")
    pts = mrcal.ref_calibration_object(
        board.cols, board.rows, inputs["calibration_object_spacing"], calobject_warp=warp
    ).reshape(-1, 3)
    res = np.full((nobs, board.n_corners, 2), np.nan)
    rts = np.zeros((nobs, 6))
    for i in range(nobs):
        icam = inputs["indices_frame_camintrinsics_camextrinsics"][i, 1]
        rts[i] = rt_cam_frame(inputs, i)
        q = mrcal.project(mrcal.transform_point_rt(rts[i], pts), inputs["lensmodel"], inputs["intrinsics"][icam])
        seen = weights_before[i].ravel() > 0
        res[i, seen] = obs[i].reshape(-1, 3)[seen, :2] - q[seen]
    outliers = (weights_before.reshape(nobs, -1) > 0) & (obs[..., 2].reshape(nobs, -1) <= 0)
    return res, outliers, rts


def calibrate_mrcal(
    observations: list[ViewObservation],
    board: BoardSpec,
    lensmodel: str,
    imagersize: tuple[int, int],
    *,
    focal_estimate_px: float | None = None,
    optimize_calobject_warp: bool = True,
    seed: int = 0,
) -> CameraSolution:
    """Calibrate one camera with mrcal (the staged solve, module docstring).

    observations: the views (unusable ones are skipped).
    imagersize: (width, height) pixels.
    focal_estimate_px: seed focal length; default: estimate_focal_px().
    Returns a CameraSolution whose model carries optimization_inputs.
    Raises TooFewViewsError (< 3 usable views), ConfigError, SolveError.
    """
    check_lensmodel(lensmodel)
    views = usable_views(observations)
    obs = observations_array(views, board)
    weights_before = obs[..., 2].copy()
    imagersizes = np.array([imagersize], dtype=np.int32)
    f0 = focal_estimate_px if focal_estimate_px is not None else estimate_focal_px(obs, board, imagersize)
    ifc = np.column_stack((np.arange(len(views)), np.zeros(len(views)))).astype(np.int32)
    inputs, stats = solve_board_problem(
        obs, ifc, imagersizes, lensmodel, board.square_m, f0,
        imagepaths=[v.name for v in views],
        optimize_calobject_warp=optimize_calobject_warp,
        seed=seed,
    )
    return solution_from_inputs(inputs, weights_before, views, board, imagersize,
                                mrcal_rms_px=float(stats["rms_reproj_error__pixels"]),
                                extra={"focal_seed_px": float(f0)})


def solution_from_inputs(
    inputs: dict[str, Any],
    weights_before: np.ndarray,
    views: list[ViewObservation],
    board: BoardSpec,
    imagersize: tuple[int, int],
    *,
    mrcal_rms_px: float | None = None,
    extra: dict[str, Any] | None = None,
) -> CameraSolution:
    """The CameraSolution of a solved mono problem (one camera, one frame
    per view in ``views`` order).

    weights_before: (Nviews, rows, cols) observation weights before the
    solve (outlier rejection marks rejected corners -1 in place)."""
    res, outl, rts = view_results(inputs, weights_before, board)
    inl = (weights_before.reshape(len(views), -1) > 0) & ~outl
    names = [v.name for v in views]
    model = models_from_inputs(inputs)[0]
    warp = inputs.get("calobject_warp")
    return CameraSolution(
        lensmodel=inputs["lensmodel"],
        intrinsics=np.array(inputs["intrinsics"][0], dtype=np.float64),
        imagersize=(int(imagersize[0]), int(imagersize[1])),
        rms_px=rms(res, inl),
        per_view_rms_px={n: rms(res[i], inl[i]) for i, n in enumerate(names)},
        residuals={n: res[i] for i, n in enumerate(names)},
        outlier_mask={n: outl[i] for i, n in enumerate(names)},
        rt_cam_board={n: rts[i] for i, n in enumerate(names)},
        model=model,
        backend="mrcal",
        extra={
            **(extra or {}),
            "calobject_warp_m": None if warp is None else [float(x) for x in warp],
            "mrcal_rms_px": rms(res, inl) if mrcal_rms_px is None else mrcal_rms_px,
            "noutliers_board": int(outl.sum()),
        },
    )


def expand_intrinsics(intrinsics: np.ndarray, lensmodel: str, seed: int = 0) -> np.ndarray:
    """Intrinsics of one camera re-expressed for ``lensmodel`` (an OpenCV
    model or LENSMODEL_PINHOLE): shared leading parameters are kept, missing
    distortion terms get the tiny values :func:`_expand_intrinsics` uses,
    extra ones are dropped."""
    n = mrcal.lensmodel_num_params(lensmodel)
    core = np.asarray(intrinsics, dtype=np.float64)[None, :4]
    out = _expand_intrinsics(lensmodel, core, seed)[0]
    k = min(n, len(intrinsics))
    out[4:k] = np.asarray(intrinsics, dtype=np.float64)[4:k]
    return out


def refine_mrcal(
    views: list[ViewObservation],
    board: BoardSpec,
    imagersize: tuple[int, int],
    intrinsics0: np.ndarray,
    rt_cam_board0: np.ndarray,
    ladder: list[str],
    *,
    optimize_calobject_warp: bool = True,
    seed: int = 0,
    calobject_warp0: np.ndarray | None = None,
    outliers0: np.ndarray | None = None,
) -> tuple[dict[str, Any], np.ndarray]:
    """Solve one camera from a given seed through a ladder of OpenCV-family
    lens models (e.g. PINHOLE -> OPENCV4 -> OPENCV8), each step seeded by
    the previous one; the last step also solves the board warp (when
    ``optimize_calobject_warp``). Outlier rejection and regularisation on,
    as in the staged solve.

    views: usable views; intrinsics0: any OpenCV-family intrinsics (fx, fy,
    cx, cy, ...); rt_cam_board0: (Nviews, 6) board poses;
    calobject_warp0: (2,) m, a warp already solved (a warm start): the last
    step then solves the warp with everything else in one optimisation
    instead of two; outliers0: (Nviews, rows * cols) bool, corners an
    earlier solve rejected as outliers: they start rejected (still reported
    as outliers), so outlier rejection does not have to find them again.
    Returns (optimization_inputs, weights before the solve (Nviews, rows,
    cols)). Raises SolveError.
    """
    for lm in ladder:
        check_lensmodel(lm)
    obs = observations_array(views, board)
    weights_before = obs[..., 2].copy()
    if outliers0 is not None:
        w = obs[..., 2].reshape(len(views), -1)
        w[np.asarray(outliers0, bool) & (w > 0)] = -1.0
        obs[..., 2] = w.reshape(obs.shape[:-1])
    n = len(views)
    icce = np.column_stack((np.arange(n), np.zeros(n), -np.ones(n))).astype(np.int32)
    intr = np.asarray(intrinsics0, dtype=np.float64)
    inputs: dict[str, Any] = {}
    try:
        for k, lm in enumerate(ladder):
            last = k == len(ladder) - 1
            inputs = dict(
                intrinsics=expand_intrinsics(intr, lm, seed)[None, :],
                lensmodel=lm,
                rt_cam_ref=None,
                rt_ref_frame=np.array(rt_cam_board0 if k == 0 else inputs["rt_ref_frame"], dtype=np.float64),
                points=None, observations_point=None, indices_point_camintrinsics_camextrinsics=None,
                observations_board=obs,
                indices_frame_camintrinsics_camextrinsics=icce,
                imagersizes=np.array([imagersize], dtype=np.int32),
                calibration_object_spacing=board.square_m,
                calobject_warp=None,
                do_optimize_intrinsics_core=True,
                do_optimize_intrinsics_distortions=lm != "LENSMODEL_PINHOLE",
                do_optimize_extrinsics=False,
                do_optimize_frames=True,
                do_optimize_calobject_warp=False,
                do_apply_outlier_rejection=True,
                do_apply_regularization=True,
                imagepaths=[v.name for v in views],
                verbose=False,
            )
            warm_warp = last and optimize_calobject_warp and calobject_warp0 is not None
            if warm_warp:
                inputs["calobject_warp"] = np.array(calobject_warp0, dtype=np.float64).reshape(2)
                inputs["do_optimize_calobject_warp"] = True
            mrcal.optimize(**inputs)
            if last and optimize_calobject_warp and not warm_warp:
                inputs["calobject_warp"] = np.zeros((2,))
                inputs["do_optimize_calobject_warp"] = True
                mrcal.optimize(**inputs)
            intr = inputs["intrinsics"][0]
    except Exception as e:  # mrcal raises bare Exception
        raise SolveError(f"mrcal solve failed: {e}") from e
    if not np.all(np.isfinite(inputs["intrinsics"])):
        raise SolveError("mrcal solve diverged (non-finite intrinsics)")
    return inputs, weights_before

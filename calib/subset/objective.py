"""The subset objective e(s) (papers.md part B, eq. 3) and its robust variants.

e(s): calibrate from the views in s alone, then score the per-view mean
reprojection error over ALL n views; the views outside s are posed by PnP
(in pixels, fixed intrinsics) with the subset's intrinsics. Both backends:

- ``mrcal``: ``mrcal.optimize`` warm-started from a seed (intrinsics and board
  poses of the all-image or current-best solution), regularised, no outlier
  rejection inside the search;
- ``opencv``: ``cv2.calibrateCamera`` with ``CALIB_USE_INTRINSIC_GUESS`` from the
  seed intrinsics (OpenCV computes its own initial board poses).

Objectives map per-view errors (..., n) to a scalar (...,):
``mean`` (the paper's; all views have the same number of corners, so it is the
mean over all corners), ``median``, ``trimmed_mean`` (mean of the lowest 80 %)
and ``robust`` (capped mean, see ``robust_objective``).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import mrcal
import numpy as np

from calib.errors import ConfigError, SolveError
from calib.subset.views import ViewSet, project, refine_poses, view_errors

OBJECTIVES = ("mean", "median", "trimmed_mean", "robust")

_CV_FLAGS = {
    "LENSMODEL_PINHOLE": cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "LENSMODEL_OPENCV4": cv2.CALIB_FIX_K3,
    "LENSMODEL_OPENCV5": 0,
    "LENSMODEL_OPENCV8": cv2.CALIB_RATIONAL_MODEL,
}


@dataclass
class Solution:
    """A calibration of one camera on a subset, with every view posed.

    intrinsics: (k,) mrcal order. rt: (n, 6) rt_cam_board of ALL views (from
    the solve for views in the subset, PnP for the others).
    errors: (n,) per-view mean corner error, pixels.
    """

    intrinsics: np.ndarray
    rt: np.ndarray
    errors: np.ndarray
    mask: np.ndarray  # (n,) bool, the subset


def objective_value(errors: np.ndarray, objective: str) -> np.ndarray:
    """Scalar objective over the last axis of per-view errors (..., n) -> (...,)."""
    e = np.asarray(errors, dtype=np.float64)
    if objective == "mean":
        return e.mean(axis=-1)
    if objective == "median":
        return np.median(e, axis=-1)
    if objective == "trimmed_mean":
        k = max(1, int(np.ceil(0.8 * e.shape[-1])))
        return np.sort(e, axis=-1)[..., :k].mean(axis=-1)
    if objective == "robust":
        return robust_objective(e)
    raise ConfigError(f"unknown subset objective {objective!r}; expected one of {OBJECTIVES}")


def robust_objective(e: np.ndarray) -> np.ndarray:
    """Capped mean of per-view errors (..., n) -> (...,), pixels.

    Each view's error is capped at c = median + max(3 sigma, median), sigma =
    1.4826 MAD: a view far from the others (another camera, board, a
    mis-detection) adds at most c, so bending the model toward it cannot pay
    off, while views inside the bulk count fully as in the paper's mean.
    """
    med = np.median(e, axis=-1, keepdims=True)
    sigma = 1.4826 * np.median(np.abs(e - med), axis=-1, keepdims=True)
    cap = med + np.maximum(3.0 * sigma, med)
    return np.minimum(e, cap).mean(axis=-1)


def cv_flags(lensmodel: str) -> int:
    """cv2.calibrateCamera flags reproducing an mrcal OpenCV-family model."""
    try:
        return _CV_FLAGS[lensmodel]
    except KeyError:
        raise ConfigError(f"the opencv backend supports {sorted(_CV_FLAGS)}, not {lensmodel}") from None


def _k_dist(lensmodel: str, intrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    K = np.array([[intrinsics[0], 0, intrinsics[2]], [0, intrinsics[1], intrinsics[3]], [0, 0, 1.0]])
    dist = np.zeros(8)
    d = intrinsics[4:]
    dist[: len(d)] = d
    return K, dist


def _from_cv(lensmodel: str, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    nd = mrcal.lensmodel_num_params(lensmodel) - 4
    d = np.zeros(max(nd, 0))
    dd = np.ravel(dist)
    d[: min(nd, len(dd))] = dd[: min(nd, len(dd))]
    return np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], d])


def _cv_lists(vs: ViewSet, idx: np.ndarray) -> tuple[list, list]:
    objs, imgs = [], []
    for i in idx:
        s = vs.seen[i]
        objs.append(vs.obj[s].astype(np.float32))
        imgs.append(vs.q[i][s].astype(np.float32).reshape(-1, 1, 2))
    return objs, imgs


def solve_opencv(vs: ViewSet, lensmodel: str, idx: np.ndarray, intr0: np.ndarray | None,
                 max_iter: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """cv2.calibrateCamera on views idx; warm (intrinsic guess) when intr0 is given.

    Returns (intrinsics (k,), rt (len(idx), 6)).
    """
    objs, imgs = _cv_lists(vs, idx)
    flags = cv_flags(lensmodel)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, max_iter, 1e-9)
    if intr0 is None:
        K, dist = None, None
    else:
        K, dist = _k_dist(lensmodel, intr0)
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    try:
        _, K, dist, rvecs, tvecs = cv2.calibrateCamera(objs, imgs, vs.imagersize, K, dist,
                                                       flags=flags, criteria=crit)
    except cv2.error as exc:
        raise SolveError(f"cv2.calibrateCamera failed: {exc}") from None
    rt = np.hstack([np.reshape(rvecs, (-1, 3)), np.reshape(tvecs, (-1, 3))])
    return _from_cv(lensmodel, K, dist), rt


def solve_mrcal(vs: ViewSet, lensmodel: str, idx: np.ndarray, intr0: np.ndarray,
                rt0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """mrcal.optimize on views idx from the seed intr0 (k,), rt0 (len(idx), 6);
    no outlier rejection. Returns (intrinsics (k,), rt (len(idx), 6))."""
    b = vs.board
    obs = np.zeros((len(idx), b.rows, b.cols, 3))
    obs[..., :2] = vs.q[idx].reshape(len(idx), b.rows, b.cols, 2)
    obs[..., 2] = np.where(vs.seen[idx], 1.0, -1.0).reshape(len(idx), b.rows, b.cols)
    intr = np.array(intr0, dtype=np.float64)[None, :].copy()
    frames = np.array(rt0, dtype=np.float64).copy()
    ind = np.zeros((len(idx), 3), dtype=np.int32)
    ind[:, 0] = np.arange(len(idx))
    ind[:, 2] = -1
    try:
        mrcal.optimize(intrinsics=intr, rt_cam_ref=np.zeros((0, 6)), rt_ref_frame=frames,
                       observations_board=obs, indices_frame_camintrinsics_camextrinsics=ind,
                       lensmodel=lensmodel, imagersizes=np.array([vs.imagersize], dtype=np.int32),
                       calibration_object_spacing=b.square_m,
                       do_optimize_intrinsics_core=True, do_optimize_intrinsics_distortions=True,
                       do_optimize_extrinsics=False, do_optimize_frames=True,
                       do_optimize_calobject_warp=False,
                       do_apply_outlier_rejection=False, do_apply_regularization=True,
                       verbose=False)
    except Exception as exc:  # noqa: BLE001 - mrcal raises plain Exceptions on failure
        raise SolveError(f"mrcal.optimize failed: {exc}") from None
    return intr[0], frames


def finish(vs: ViewSet, lensmodel: str, mask: np.ndarray, intr: np.ndarray,
           rt_in: np.ndarray, rt_seed: np.ndarray) -> Solution:
    """Pose the views outside the subset by PnP and score every view."""
    idx_in, idx_out = np.flatnonzero(mask), np.flatnonzero(~mask)
    rt = np.array(rt_seed, dtype=np.float64, copy=True)
    rt[idx_in] = rt_in
    rt[idx_out] = refine_poses(lensmodel, intr, vs, rt_seed[idx_out], idx_out)
    err = view_errors(project(lensmodel, intr, rt, vs.obj), vs)
    if not np.all(np.isfinite(err)):
        err = np.where(np.isfinite(err), err, 1e6)
    return Solution(intr, rt, err, mask.copy())


def evaluate(vs: ViewSet, lensmodel: str, backend: str, mask: np.ndarray,
             seed: Solution) -> Solution:
    """Exact e(s) ingredients for one subset (mask (n,) bool): warm-started
    from ``seed`` (intrinsics and all n poses). A failed solve scores 1e6 px."""
    idx = np.flatnonzero(mask)
    try:
        if backend == "mrcal":
            intr, rt_in = solve_mrcal(vs, lensmodel, idx, seed.intrinsics, seed.rt[idx])
        elif backend == "opencv":
            intr, rt_in = solve_opencv(vs, lensmodel, idx, seed.intrinsics)
        else:
            raise ConfigError(f"unknown backend {backend!r}")
        if not np.all(np.isfinite(intr)):
            raise SolveError("non-finite intrinsics")
        return finish(vs, lensmodel, mask, intr, rt_in, seed.rt)
    except SolveError:
        return Solution(seed.intrinsics, seed.rt, np.full(vs.n, 1e6), mask.copy())


def has_cold_start(lensmodel: str, backend: str) -> bool:
    """True when :func:`cold_solve` can start ``lensmodel`` from nothing (the
    OpenCV family); other mrcal models (splined, ...) need a seed solution."""
    return backend == "opencv" or lensmodel in _CV_FLAGS


def cold_solve(vs: ViewSet, lensmodel: str, backend: str, mask: np.ndarray | None = None) -> Solution:
    """A calibration from scratch (no seed) on the views of mask (default all):
    OpenCV's closed-form initialisation + LM; for mrcal that result seeds
    ``mrcal.optimize``. This is also the 'plain cold-start' baseline."""
    mask = np.ones(vs.n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    idx = np.flatnonzero(mask)
    cv_model = lensmodel if lensmodel in _CV_FLAGS else "LENSMODEL_OPENCV5"
    if backend == "opencv":
        cv_flags(lensmodel)
    # the rational model is unstable from a cold start: seed it with OPENCV5
    init_model = "LENSMODEL_OPENCV5" if cv_model == "LENSMODEL_OPENCV8" else cv_model
    intr5, rt_in = solve_opencv(vs, init_model, idx, None, max_iter=60)
    k = mrcal.lensmodel_num_params(lensmodel)
    intr = np.zeros(k)
    intr[: min(k, len(intr5))] = intr5[: min(k, len(intr5))]
    if backend == "opencv":
        if lensmodel != init_model:
            intr, rt_in = solve_opencv(vs, lensmodel, idx, intr, max_iter=60)
    else:
        if lensmodel not in _CV_FLAGS:
            raise ConfigError(f"cold start for {lensmodel} needs a seed solution")
        intr, rt_in = solve_mrcal(vs, lensmodel, idx, intr, rt_in)
    rt_seed = np.zeros((vs.n, 6))
    rt_seed[idx] = rt_in
    out = np.flatnonzero(~mask)
    if len(out):
        rt_seed[out] = pnp_init(vs, lensmodel, intr, out)
    return finish(vs, lensmodel, mask, intr, rt_in, rt_seed)


def pnp_init(vs: ViewSet, lensmodel: str, intr: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Initial poses for views idx: cv2.solvePnP on unprojected (normalised) corners."""
    rts = []
    for i in idx:
        s = vs.seen[i]
        v = mrcal.unproject(vs.q[i][s], lensmodel, intr)
        xy = (v[:, :2] / v[:, 2:3]).astype(np.float64)
        ok, rvec, tvec = cv2.solvePnP(vs.obj[s], xy, np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
        rts.append(np.concatenate([rvec.ravel(), tvec.ravel()]) if ok else np.r_[0, 0, 0, 0, 0, 1.0])
    return np.array(rts)

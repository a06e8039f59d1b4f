"""The one entry point the pipeline calls per camera: ``assess_camera``.

quality_doc (the contract; extra keys allowed):

    {"mpe_px", "chi2", "nu", "reduced_chi2", "p_value", "sigma_px",
     "sigma_source": "config"|"estimated",
     "uncertainty_px": {"working_distance": {"max", "p95", "median"},
                        "infinity": {...}} | null when unavailable,
     "verdict": {"pass", "gates": [{"name", "value", "threshold", "pass",
                                    "applicable"[, "why"]}],
                 "reasons": [{"code": "implausible_solution", ...}]
                 (calib.quality.solve_verdict, calib.quality.gates)},
     "roi": {"kind", ...} (calib.roi; the ROI every max / fraction is over),
     "roi_description": str,
     "valid_intrinsics_region": {"contour_px": [[x, y], ...] | null,
         "threshold_px", "observed_sigma_px", "valid_roi_fraction",
         "description": str, "method"} (calib.quality.valid_region),
     "coverage" (over the ROI), "coverage_full_image", "coverage_hull",
     "working_distance_m", "next_view": {...} (over the ROI),
     "confidence", "alpha", "beta", "s_px", "uncertainty_available",
     "notes": [str]}

mpe_px, uncertainty_px and coverage are over the ROI; None (JSON null)
where a figure is unavailable, never NaN.

extras (numpy, for the report):

    "uncertainty_working_distance": (40, 60) px  | absent when unavailable
    "uncertainty_infinity":         (40, 60) px
    "uncertainty_grid_px":          (40, 60, 2) pixel positions of those grids
    "prediction_surface":           (25, 25) px half-width of the 95 % band
    "prediction_grid_px":           (25, 25, 2)
    "coverage_counts":              (10, 10) corners per cell (row = image y)
    "coverage_in_roi":              (10, 10) bool, cells counted
    "uncertainty_roi_mask":         (40, 60) bool, grid points in the ROI
    "prediction_roi_mask":          (25, 25) bool
    "roi":                          the ROI dict
    "valid_intrinsics_region_px":   (N, 2) contour | absent when not computed
    "coverage_hull_px":             (K, 2) convex hull of all corners
    "corners_px":                   (M, 2) all inlier corners
    "next_view_candidates":         list of dicts, best first
    "uncertainty_context":          the UncertaintyContext of the solve
"""
from __future__ import annotations

from typing import Any

import mrcal
import numpy as np

from calib.boards import BoardSpec
from calib.config import CalibrationConfig
from calib.quality.coverage import coverage_from_corners, solution_corners
from calib.quality.fit import fit_statistics, solution_free_parameters, solution_residuals
from calib.quality.gates import DEFAULT_GATES, evaluate_gates
from calib.quality.guidance import next_view
from calib.quality.prediction import mpe, prediction_surface, student_beta
from calib.quality.solve_verdict import apply_solve_checks
from calib.quality.uncertainty import build_context, grid_stats, uncertainty_grid
from calib.quality.valid_region import ValidRegion, compute_valid_region, describe_region, valid_roi_fraction
from calib.roi import check_roi_fits, describe_roi, roi_dict, roi_mask
from calib.types import CameraSolution, ViewObservation


def median_board_distance(solution: CameraSolution, board: BoardSpec) -> float | None:
    """Median camera-to-board-centre distance (m) over the solution's views."""
    centre = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0])
    d = [float(np.linalg.norm(mrcal.transform_point_rt(np.asarray(rt, float), centre)))
         for rt in solution.rt_cam_board.values()]
    return float(np.median(d)) if d else None


def assess_camera(solution: CameraSolution, observations: list[ViewObservation], board: BoardSpec,
                  config: CalibrationConfig, *, guidance: bool = True, valid_region: bool = True,
                  grid: tuple[int, int] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Quality figures and verdict of one calibrated camera (module docstring).

    Side effect: the valid-intrinsics region is set on ``solution.model``
    (when computed), so every .cameramodel written from it carries it.
    Raises ConfigError when the ROI does not fit the image (a polygon).
    guidance=False skips the next-view ranking (a caller ranking its own
    candidates from extras["uncertainty_context"]). valid_region=False skips
    mrcal's valid-intrinsics region (the costliest part: a live capture state
    whose gates do not ask for ``valid_roi_fraction``); grid (nx, ny): the
    uncertainty map's grid instead of its default 60 x 40."""
    gates = dict(config.gates) if config.gates else dict(DEFAULT_GATES)
    # the prediction band's level (the MPE is its half-width); the alpha gate's
    # threshold is the chi2 test's significance level, a separate figure
    alpha = 1.0 - float(config.confidence)
    size = (int(solution.imagersize[0]), int(solution.imagersize[1]))
    roi = roi_dict(config.roi)
    check_roi_fits(roi, size)
    notes: list[str] = []
    oi = solution.extra.get("optimization_inputs")  # decoded dict, when the backend keeps one
    if oi is None and solution.model is not None:
        oi = solution.model.optimization_inputs()
    fit = fit_statistics(solution_residuals(solution), solution_free_parameters(solution, oi), config.sigma_px)
    wd = config.working_distance_m or median_board_distance(solution, board) or 1.0
    cov = coverage_from_corners(solution_corners(observations, solution), size, roi=roi)
    extras: dict[str, Any] = {"coverage_counts": cov.counts, "coverage_hull_px": cov.hull, "corners_px": cov.corners,
                              "coverage_in_roi": cov.in_roi, "roi": roi}

    ctx = None
    if oi is not None:
        try:
            ctx = build_context(solution.model, oi)
        except ValueError as e:  # e.g. moving cameras, failed factorization
            notes.append(f"uncertainty unavailable: {e}")
    else:
        notes.append(f"uncertainty unavailable: the {solution.backend} solve keeps no optimization inputs")

    unc_doc = None
    mpe_px = None
    nv: dict[str, Any] = {"available": False, "reason": "needs the solve's covariance (mrcal backend)"}
    if ctx is not None:
        # the input-noise level propagated into the uncertainty map is the same
        # sigma the fit statistics use (prior when configured, else estimated)
        gx, gy = grid or (60, 40)
        u_wd, qg = uncertainty_grid(ctx, fit.sigma_px, wd, gx, gy)
        u_inf, _ = uncertainty_grid(ctx, fit.sigma_px, None, gx, gy)
        mask_u = roi_mask(roi, size, qg)
        unc_doc = {"working_distance": grid_stats(u_wd, mask_u), "infinity": grid_stats(u_inf, mask_u)}
        surf, qp = prediction_surface(ctx, fit.s2_px2, fit.nu, wd, alpha)
        mask_p = roi_mask(roi, size, qp)
        mpe_px = mpe(surf, mask_p)
        if mpe_px is None:
            notes.append("MPE unavailable: the model projects no point of the ROI's grid")
        extras.update(uncertainty_working_distance=u_wd, uncertainty_infinity=u_inf, uncertainty_grid_px=qg,
                      prediction_surface=surf, prediction_grid_px=qp, uncertainty_roi_mask=mask_u,
                      prediction_roi_mask=mask_p)
        if guidance:
            nv, cands = next_view(ctx, board, fit.s2_px2, fit.nu, wd, alpha, roi_mask=mask_p)
            extras["next_view_candidates"] = cands
        else:
            nv = {"available": False, "reason": "not asked for"}
        extras["uncertainty_context"] = ctx  # for callers ranking their own what-if views

    region = (compute_valid_region(solution.model, oi) if valid_region
              else ValidRegion(None, None, None, "not computed (a live capture state whose gates do not ask for it)"))
    if region.contour_px is not None and solution.model is not None:
        solution.model.valid_intrinsics_region(region.contour_px)
        extras["valid_intrinsics_region_px"] = region.contour_px
    valid_frac = valid_roi_fraction(region.contour_px, roi, size)
    region_doc = {
        "contour_px": None if region.contour_px is None else region.contour_px.tolist(),
        "threshold_px": region.threshold_px,
        "observed_sigma_px": region.observed_sigma_px,
        "valid_roi_fraction": valid_frac,
        "description": describe_region(region.contour_px, cov.corners, size, region.reason),
        "method": "mrcal-calibrate-cameras' default (--valid-intrinsics-region-parameters 1 0.5 1.5 3 0): "
                  "projection uncertainty at infinity < 1 x the observed pixel noise"
                  + ("" if solution.lensmodel.startswith("LENSMODEL_SPLINED") else
                     "; per cell |mean residual| < 0.5 px, stdev < 1.5 x the noise, > 3 observations"),
    }

    values = {
        "mpe_px": mpe_px, "p_value": fit.p_value, "reduced_chi2": fit.reduced_chi2, "coverage": cov.fraction,
        "rms_px": solution.rms_px, "valid_roi_fraction": valid_frac,
        "uncertainty_max_working_distance": unc_doc["working_distance"]["max"] if unc_doc else None,
        "uncertainty_max_infinity": unc_doc["infinity"]["max"] if unc_doc else None,
    }
    sigma_known = fit.sigma_source == "config"
    if not sigma_known:
        notes.append("sigma estimated from the residuals: chi2 = nu by construction, the p-value is not a test "
                     "(the chi2 gates are not applicable; set sigma_px)")
    doc = {
        "mpe_px": mpe_px,
        "chi2": fit.chi2,
        "nu": fit.nu,
        "reduced_chi2": fit.reduced_chi2,
        "p_value": fit.p_value,
        "sigma_px": fit.sigma_px,
        "sigma_source": fit.sigma_source,
        "s_px": float(np.sqrt(fit.s2_px2)),
        "confidence": float(config.confidence),
        "alpha": alpha,
        "beta": student_beta(alpha, fit.nu),
        "uncertainty_available": unc_doc is not None,
        "uncertainty_px": unc_doc,
        "verdict": apply_solve_checks(evaluate_gates(values, gates, sigma_known=sigma_known),
                                      solution.extra.get("solve_checks")),
        "roi": roi,
        "roi_description": describe_roi(roi),
        "valid_intrinsics_region": region_doc,
        "coverage": cov.fraction,
        "coverage_full_image": cov.fraction_full_image,
        "coverage_hull": cov.hull_fraction,
        "working_distance_m": float(wd),
        "working_distance_source": "config" if config.working_distance_m else "median board distance",
        "next_view": nv,
        "notes": notes,
    }
    return doc, extras

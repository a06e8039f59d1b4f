"""The one entry point the pipeline calls per camera: ``assess_camera``.

quality_doc (the contract; extra keys allowed):

    {"mpe_px", "chi2", "nu", "reduced_chi2", "p_value", "sigma_px",
     "sigma_source": "config"|"estimated",
     "uncertainty_px": {"working_distance": {"max", "p95", "median"},
                        "infinity": {...}} | null when unavailable,
     "verdict": {"pass", "gates": [{"name", "value", "threshold", "pass"}],
                 "reasons": [{"code": "implausible_solution", ...}]
                 (calib.quality.solve_verdict)},
     "coverage", "coverage_hull", "working_distance_m", "next_view": {...},
     "alpha", "beta", "s_px", "uncertainty_available", "notes": [str]}

extras (numpy, for the report):

    "uncertainty_working_distance": (40, 60) px  | absent when unavailable
    "uncertainty_infinity":         (40, 60) px
    "uncertainty_grid_px":          (40, 60, 2) pixel positions of those grids
    "prediction_surface":           (25, 25) px half-width of the 95 % band
    "prediction_grid_px":           (25, 25, 2)
    "coverage_counts":              (10, 10) corners per cell (row = image y)
    "coverage_hull_px":             (K, 2) convex hull of all corners
    "corners_px":                   (M, 2) all inlier corners
    "next_view_candidates":         list of dicts, best first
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
from calib.types import CameraSolution, ViewObservation


def median_board_distance(solution: CameraSolution, board: BoardSpec) -> float | None:
    """Median camera-to-board-centre distance (m) over the solution's views."""
    centre = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0])
    d = [float(np.linalg.norm(mrcal.transform_point_rt(np.asarray(rt, float), centre)))
         for rt in solution.rt_cam_board.values()]
    return float(np.median(d)) if d else None


def assess_camera(solution: CameraSolution, observations: list[ViewObservation], board: BoardSpec,
                  config: CalibrationConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """Quality figures and verdict of one calibrated camera (module docstring)."""
    gates = dict(config.gates) if config.gates else dict(DEFAULT_GATES)
    # the prediction band's level (the MPE is its half-width); the alpha gate's
    # threshold is the chi2 test's significance level, a separate figure
    alpha = 1.0 - float(config.confidence)
    notes: list[str] = []
    oi = solution.extra.get("optimization_inputs")  # decoded dict, when the backend keeps one
    if oi is None and solution.model is not None:
        oi = solution.model.optimization_inputs()
    fit = fit_statistics(solution_residuals(solution), solution_free_parameters(solution, oi), config.sigma_px)
    wd = config.working_distance_m or median_board_distance(solution, board) or 1.0
    cov = coverage_from_corners(solution_corners(observations, solution), solution.imagersize)
    extras: dict[str, Any] = {"coverage_counts": cov.counts, "coverage_hull_px": cov.hull, "corners_px": cov.corners}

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
        u_wd, qg = uncertainty_grid(ctx, fit.sigma_px, wd)
        u_inf, _ = uncertainty_grid(ctx, fit.sigma_px, None)
        unc_doc = {"working_distance": grid_stats(u_wd), "infinity": grid_stats(u_inf)}
        surf, qp = prediction_surface(ctx, fit.s2_px2, fit.nu, wd, alpha)
        mpe_px = mpe(surf)
        extras.update(uncertainty_working_distance=u_wd, uncertainty_infinity=u_inf, uncertainty_grid_px=qg,
                      prediction_surface=surf, prediction_grid_px=qp)
        nv, cands = next_view(ctx, board, fit.s2_px2, fit.nu, wd, alpha)
        extras["next_view_candidates"] = cands

    values = {
        "mpe_px": mpe_px, "p_value": fit.p_value, "reduced_chi2": fit.reduced_chi2, "coverage": cov.fraction,
        "rms_px": solution.rms_px,
        "uncertainty_max_working_distance": unc_doc["working_distance"]["max"] if unc_doc else None,
        "uncertainty_max_infinity": unc_doc["infinity"]["max"] if unc_doc else None,
    }
    if fit.sigma_source == "estimated":
        notes.append("sigma estimated from the residuals: chi2 = nu by construction, the p-value is not a test")
    doc = {
        "mpe_px": mpe_px,
        "chi2": fit.chi2,
        "nu": fit.nu,
        "reduced_chi2": fit.reduced_chi2,
        "p_value": fit.p_value,
        "sigma_px": fit.sigma_px,
        "sigma_source": fit.sigma_source,
        "s_px": float(np.sqrt(fit.s2_px2)),
        "alpha": alpha,
        "beta": student_beta(alpha, fit.nu),
        "uncertainty_available": unc_doc is not None,
        "uncertainty_px": unc_doc,
        "verdict": apply_solve_checks(evaluate_gates(values, gates, sigma_known=fit.sigma_source == "config"),
                                      solution.extra.get("solve_checks")),
        "coverage": cov.fraction,
        "coverage_hull": cov.hull_fraction,
        "working_distance_m": float(wd),
        "working_distance_source": "config" if config.working_distance_m else "median board distance",
        "next_view": nv,
        "notes": notes,
    }
    return doc, extras

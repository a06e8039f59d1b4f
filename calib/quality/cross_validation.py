"""Cross-validation of a calibration, as mrcal recommends: split the views
into two interleaved halves, calibrate each, and compare the two models with
``mrcal.projection_diff``. If the lens model fits and the noise is what the
residuals say, the two halves differ only by noise, so the difference must lie
within the bound the two halves' projection uncertainties predict.

quality.cross_validation (the contract; extra keys allowed):

    {"available": true, "halves": [n_even, n_odd] views, "lensmodel",
     "distance_m", "confidence", "k": bound factor,
     "points_total": grid points, "points_compared": inside both valid regions,
     "agreement": fraction of compared points with diff <= bound,
     "target": 0.95, "pass": agreement >= target,
     "diff_px": {"max", "p95", "median"}, "bound_px": {"max", "p95", "median"},
     "valid_region": where the valid-intrinsics regions came from}
    | {"available": false, "reason": str}

The bound per grid point: diff = q1 - q0 of two independent solves has
covariance Var0 + Var1 (each the worst-direction variance, px^2, with the
half's own residual noise), and |diff| <= k sqrt(Var0 + Var1) with
k = sqrt(chi2_2^-1(confidence)) holds with at least that probability.
Points are compared only inside both halves' valid-intrinsics regions.
Units: px, metres.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mrcal
import numpy as np

from calib.quality.distributions import chi2_ppf
from calib.quality.fit import fit_statistics, solution_free_parameters, solution_residuals
from calib.quality.uncertainty import build_context, grid_points, projection_covariance, worst_direction_stdev
from calib.quality.valid_region import MRCAL_DEFAULT_PARAMETERS, compute_valid_region, inside_region
from calib.types import CameraSolution, ViewObservation

TARGET_AGREEMENT = 0.95
GRID_WIDTH = 60


def interleaved_halves(views: list[ViewObservation]) -> tuple[list[ViewObservation], list[ViewObservation]]:
    """Views 0, 2, 4, ... and 1, 3, 5, ... (input order)."""
    return views[0::2], views[1::2]


def _optimization_inputs(solution: CameraSolution) -> dict | None:
    oi = solution.extra.get("optimization_inputs")
    if oi is None and solution.model is not None:
        oi = solution.model.optimization_inputs()
    return oi


def valid_region(model: mrcal.cameramodel, optimization_inputs: dict,
                 distance_m: float | None) -> np.ndarray | None:
    """(K, 2) px contour of the model's valid-intrinsics region: the model's own
    when it has a non-empty one, else calib.quality.valid_region's (mrcal-
    calibrate-cameras' thresholds) at distance_m (None: infinity, mrcal's
    default). At infinity a capture taken close to the board is often
    uncertain everywhere (an empty region), hence the comparison distance."""
    region = model.valid_intrinsics_region()
    if region is not None and len(region) >= 3:
        return np.asarray(region, float)
    k_unc, k_mean, k_std, k_count, _ = MRCAL_DEFAULT_PARAMETERS
    computed = compute_valid_region(model, optimization_inputs,
                                    (k_unc, k_mean, k_std, k_count, 0.0 if distance_m is None else distance_m))
    c = computed.contour_px
    return c if c is not None and len(c) >= 3 else None


def _inside(q: np.ndarray, region: np.ndarray | None) -> np.ndarray:
    """(...) bool: pixels q (..., 2) inside a closed contour (K, 2); NaN rows are outside."""
    if region is None:
        return np.zeros(q.shape[:-1], bool)
    ok = np.isfinite(q).all(axis=-1)
    return inside_region(region, np.where(ok[..., None], q, -1e9)) & ok


def _stats(v: np.ndarray) -> dict[str, float | None]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"max": None, "p95": None, "median": None}
    return {"max": float(v.max()), "p95": float(np.percentile(v, 95)), "median": float(np.median(v))}


def _half_noise(solution: CameraSolution, oi: dict, sigma_px: float | None) -> float:
    fit = fit_statistics(solution_residuals(solution), solution_free_parameters(solution, oi), sigma_px)
    return float(np.sqrt(fit.s2_px2)) if sigma_px is None else float(sigma_px)


def compare_halves(sol0: CameraSolution, sol1: CameraSolution, distance_m: float | None, *,
                   confidence: float = 0.95, sigma_px: float | None = None) -> dict[str, Any]:
    """The cross_validation document (module docstring) of two solved halves
    (mrcal models with optimization_inputs)."""
    oi0, oi1 = _optimization_inputs(sol0), _optimization_inputs(sol1)
    if sol0.model is None or sol1.model is None or oi0 is None or oi1 is None:
        return {"available": False, "reason": "the halves' solves keep no optimization inputs (mrcal backend needed)"}
    m0, m1 = sol0.model, sol1.model
    w, h = (int(v) for v in m0.imagersize())
    ny = max(2, int(round(GRID_WIDTH * h / w)))
    difflen, diff, q0, _rt10 = mrcal.projection_diff([m0, m1], gridn_width=GRID_WIDTH, gridn_height=ny,
                                                     distance=distance_m, use_uncertainties=True)
    q1 = q0 + diff
    k = float(np.sqrt(chi2_ppf(confidence, 2)))
    var = []
    for sol, oi, q in ((sol0, oi0, q0), (sol1, oi1, q1)):
        ctx = build_context(sol.model, oi)
        qq = np.where(np.isfinite(q), q, 0.0)
        cov = projection_covariance(ctx, grid_points(ctx, qq, distance_m), distance_m is None,
                                    _half_noise(sol, oi, sigma_px))
        var.append(worst_direction_stdev(cov) ** 2)
    bound = k * np.sqrt(var[0] + var[1])
    r0, r1 = valid_region(m0, oi0, distance_m), valid_region(m1, oi1, distance_m)
    mask = _inside(q0, r0) & _inside(q1, r1) & np.isfinite(difflen) & np.isfinite(bound)
    n = int(mask.sum())
    doc: dict[str, Any] = {
        "available": n > 0,
        "halves": [len(sol0.rt_cam_board), len(sol1.rt_cam_board)],
        "lensmodel": sol0.lensmodel,
        "distance_m": None if distance_m is None else float(distance_m),
        "confidence": float(confidence),
        "k": k,
        "points_total": int(difflen.size),
        "points_compared": n,
        "target": TARGET_AGREEMENT,
        "diff_px": _stats(difflen[mask]),
        "bound_px": _stats(bound[mask]),
        "valid_region": "each half's valid-intrinsics region (mrcal-calibrate-cameras' thresholds, at distance_m)",
    }
    if n == 0:
        doc["reason"] = "no grid point lies inside both halves' valid-intrinsics regions"
        doc["agreement"] = None
        doc["pass"] = False
        return doc
    agreement = float(np.mean(difflen[mask] <= bound[mask]))
    doc.update(agreement=agreement, **{"pass": agreement >= TARGET_AGREEMENT})
    return doc


SolveHalf = Callable[[list[ViewObservation]], CameraSolution]


def cross_validate(solution: CameraSolution, views: list[ViewObservation], solve_half: SolveHalf,
                   distance_m: float | None, *, confidence: float = 0.95, sigma_px: float | None = None,
                   min_views: int = 3) -> dict[str, Any]:
    """Calibrate the two interleaved halves of the views ``solution`` used
    (input order) with ``solve_half`` (the job's own solve with the solution's
    lens model and the mrcal backend: calib.pipeline passes it, so this
    module stays below calib.mono), then :func:`compare_halves`. Returns the
    cross_validation document; a half that raises CalibError makes it
    unavailable."""
    from calib.errors import CalibError

    if solution.backend != "mrcal":
        return {"available": False, "reason": f"needs the mrcal backend (this solve used {solution.backend})"}
    used = [v for v in views if v.usable and v.name in solution.rt_cam_board]
    a, b = interleaved_halves(used)
    if min(len(a), len(b)) < min_views:
        return {"available": False, "reason": f"{len(used)} views: each half needs at least {min_views}"}
    halves = []
    for half in (a, b):
        try:
            halves.append(solve_half(half))
        except CalibError as e:
            return {"available": False, "reason": f"a half did not calibrate: {e}"}
    return compare_halves(halves[0], halves[1], distance_m, confidence=confidence, sigma_px=sigma_px)

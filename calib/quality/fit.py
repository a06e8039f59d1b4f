"""Goodness of fit (papers.md part A, eq. 1-3).

chi2 = sum r_i^2 / sigma^2 over every residual coordinate, nu = measurements -
free parameters, reduced chi2 = chi2 / nu, p-value C = 1 - CDF_chi2(chi2; nu).
When no sigma prior is configured, sigma is estimated as sqrt(RSS / nu); then
chi2 = nu by construction and C ~ 0.5 says nothing: ``sigma_source`` tells
which case a number came from.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.quality.distributions import chi2_sf
from calib.types import CameraSolution


@dataclass(frozen=True)
class FitStats:
    """chi2 (dimensionless), nu (int), rss_px2 (px^2), sigma_px (px),
    s2_px2 = RSS/nu (px^2, the residual scatter per coordinate)."""

    chi2: float
    nu: int
    reduced_chi2: float
    p_value: float
    sigma_px: float
    sigma_source: str  # "config" | "estimated"
    rss_px2: float
    s2_px2: float
    n_measurements: int
    n_params: int


def fit_statistics(residuals: np.ndarray, n_params: int, sigma_px: float | None = None) -> FitStats:
    """residuals: (M,) per-coordinate residuals in px (NaNs dropped);
    n_params: free parameters of the fit; sigma_px: prior, None to estimate."""
    r = np.asarray(residuals, float).ravel()
    r = r[np.isfinite(r)]
    m = int(r.size)
    nu = m - int(n_params)
    if nu <= 0:
        raise ValueError(f"no degrees of freedom: {m} measurements, {n_params} parameters")
    rss = float(np.sum(r * r))
    s2 = rss / nu
    if sigma_px is None:
        sigma, source = float(np.sqrt(s2)), "estimated"
    else:
        sigma, source = float(sigma_px), "config"
    chi2 = rss / sigma**2
    p = chi2_sf(chi2, nu)
    return FitStats(chi2, nu, chi2 / nu, p, sigma, source, rss, s2, m, int(n_params))


def solution_residuals(solution: CameraSolution) -> np.ndarray:
    """(M,) inlier residual coordinates in px over all views of a solution."""
    parts = []
    for name, r in solution.residuals.items():
        r = np.asarray(r, float)
        keep = np.isfinite(r[:, 0])
        mask = solution.outlier_mask.get(name)
        if mask is not None:
            keep &= ~np.asarray(mask, bool)
        parts.append(r[keep].ravel())
    return np.concatenate(parts) if parts else np.zeros(0)


def solution_free_parameters(solution: CameraSolution, optimization_inputs: dict | None = None) -> int:
    """Free parameters of the solve: mrcal's state size when optimization_inputs
    are given, else intrinsics + 6 per view (OpenCV-style solve)."""
    oi = optimization_inputs
    if oi is not None:
        import mrcal

        return int(mrcal.num_states(**oi))
    return int(len(solution.intrinsics) + 6 * len(solution.residuals))

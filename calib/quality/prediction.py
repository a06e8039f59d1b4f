"""Prediction surface for a new observation (papers.md part A, eq. 4-8,
generalised to a camera model).

For a new corner observed at pixel q at distance d:

    sigma_p(q) = beta * sqrt( s2 * (1 + c(q)) ),   beta = t_inv(1 - alpha/2, nu)

s2 = RSS / nu is the residual scatter per coordinate (px^2), c(q) =
lambda_max(Var(q)) / s2 the dimensionless fit uncertainty: Var(q) is mrcal's
linearised projection covariance with the input noise set to sqrt(s2) (the
unweighted form of the spec), worst direction. MPE = max sigma_p over the
points of a 25 x 25 grid over the image that lie in the region of interest
(calib.roi).
"""
from __future__ import annotations

import numpy as np

from calib.quality.distributions import t_ppf
from calib.quality.uncertainty import (
    UncertaintyContext,
    grid_points,
    image_grid,
    projection_covariance,
    query_gradients,
)


def student_beta(alpha: float, nu: int) -> float:
    """Two-sided Student-t quantile t_inv(1 - alpha/2, nu)."""
    return t_ppf(1.0 - alpha / 2.0, nu)


def prediction_surface(ctx: UncertaintyContext, s2_px2: float, nu: int, distance_m: float,
                       alpha: float = 0.05, n: int = 25,
                       sigma_r: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Half-width of the (1 - alpha) prediction interval, (n, n) px, on an
    n x n grid (returned too, (n, n, 2) px) at distance_m."""
    q = image_grid(ctx.imagersize, n, n)
    p = grid_points(ctx, q, distance_m)
    cov = projection_covariance(ctx, p, False, float(np.sqrt(s2_px2)), sigma_r=sigma_r)
    a, b, c = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    lam = (a + c) / 2 + np.sqrt((a - c) ** 2 / 4 + b * b)
    return student_beta(alpha, nu) * np.sqrt(s2_px2 + lam), q


def mpe(surface: np.ndarray, mask: np.ndarray | None = None) -> float | None:
    """Maximum predicted error (px) of a prediction surface over mask (same
    shape, bool; None: everywhere), NaNs ignored; None when no value is finite."""
    v = np.asarray(surface, float) if mask is None else np.asarray(surface, float)[mask]
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else None


def surface_from_gradients(y: np.ndarray, sigma_r: np.ndarray, s2_px2: float, beta: float) -> np.ndarray:
    """Prediction half-width (...) px from precomputed reduced gradients y
    (..., 2, Ny) (``uncertainty.query_gradients``) and a reduced covariance
    (Ny, Ny) per unit noise: beta sqrt(s2 + s2 lambda_max(y sigma_r y'))."""
    cov = (y @ sigma_r @ np.swapaxes(y, -1, -2)) * s2_px2
    a, b, c = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    lam = (a + c) / 2 + np.sqrt((a - c) ** 2 / 4 + b * b)
    return beta * np.sqrt(s2_px2 + lam)


def grid_gradients(ctx: UncertaintyContext, distance_m: float, n: int = 25) -> np.ndarray:
    """(n, n, 2, Ny) reduced gradients on the n x n MPE grid at distance_m."""
    q = image_grid(ctx.imagersize, n, n)
    return query_gradients(ctx, grid_points(ctx, q, distance_m), False)

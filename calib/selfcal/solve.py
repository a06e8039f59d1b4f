"""Levenberg-Marquardt on the vertical residual, statistics, prediction surface.

Batched over leading "run" dimensions so Monte-Carlo benches solve thousands
of small problems at once; a single solve is the batch of one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.selfcal.geometry import RectifiedGeometry, predict_vr

N_PARAMS = 3


def residuals(geom: RectifiedGeometry, phi: np.ndarray, corr: np.ndarray, with_jacobian: bool = False):
    """r = v_r - f(u_l, v_l, u_d; phi), (..., N) px, for corr (..., N, 4) =
    (u_l, v_l, u_r, v_r) px; with_jacobian: also dr/dphi (..., N, 3)."""
    out = predict_vr(geom, phi, corr[..., 0], corr[..., 1], corr[..., 2], with_jacobian)
    if with_jacobian:
        vr, jac = out
        return corr[..., 3] - vr, -jac
    return corr[..., 3] - out


def lm_solve(geom: RectifiedGeometry, corr: np.ndarray, phi0: np.ndarray, max_iter: int = 20,
             tol: float = 1e-12) -> np.ndarray:
    """Levenberg-Marquardt (Marquardt diagonal scaling) per run: phi (..., 3) rad
    minimising sum r^2 for corr (..., N, 4) starting at phi0 (..., 3)."""
    phi = np.array(np.broadcast_to(phi0, corr.shape[:-2] + (3,)), float)
    lam = np.full(phi.shape[:-1], 1e-3)
    r, j = residuals(geom, phi, corr, True)
    cost = np.sum(r * r, axis=-1)
    eye = np.eye(3)
    for _ in range(max_iter):
        a = np.swapaxes(j, -1, -2) @ j
        g = (np.swapaxes(j, -1, -2) @ r[..., None])[..., 0]
        damp = a + lam[..., None, None] * (a * eye + 1e-12 * eye)
        step = -np.linalg.solve(damp, g[..., None])[..., 0]
        cand = phi + step
        r2, j2 = residuals(geom, cand, corr, True)
        cost2 = np.sum(r2 * r2, axis=-1)
        better = cost2 < cost
        phi = np.where(better[..., None], cand, phi)
        r = np.where(better[..., None], r2, r)
        j = np.where(better[..., None, None], j2, j)
        lam = np.where(better, lam * 0.1, lam * 10.0)
        done = np.all(np.abs(cost - cost2) <= tol * np.maximum(cost, 1e-30)) | np.all(np.abs(step) < 1e-13)
        cost = np.where(better, cost2, cost)
        if done:
            break
    return phi


@dataclass
class SelfcalFit:
    """phi (..., 3) rad; rss (...) px^2; nu int; chi2, reduced_chi2, p_value (...);
    cov_u (..., 3, 3) = (J'J)^-1 rad^2/px^2 (unweighted); rmse (...) px."""

    phi: np.ndarray
    rss: np.ndarray
    nu: int
    chi2: np.ndarray
    reduced_chi2: np.ndarray
    p_value: np.ndarray
    cov_u: np.ndarray
    rmse: np.ndarray
    sigma_px: float


def fit(geom: RectifiedGeometry, corr: np.ndarray, phi0: np.ndarray, sigma_px: float,
        max_iter: int = 20) -> SelfcalFit:
    """Solve and compute chi2 = RSS / sigma^2, nu = N - 3, C = 1 - CDF_chi2."""
    from scipy import stats  # imported where used: slow to import, and the API server never needs it
    phi = lm_solve(geom, corr, phi0, max_iter)
    r, j = residuals(geom, phi, corr, True)
    n = corr.shape[-2]
    nu = n - N_PARAMS
    if nu < 1:
        raise ValueError(f"need at least {N_PARAMS + 1} correspondences, got {n}")
    rss = np.sum(r * r, axis=-1)
    chi2 = rss / sigma_px**2
    a = np.swapaxes(j, -1, -2) @ j
    cov_u = np.linalg.inv(a + 1e-18 * np.eye(3))
    return SelfcalFit(phi, rss, nu, chi2, chi2 / nu, stats.chi2.sf(chi2, nu), cov_u,
                      np.sqrt(rss / n), sigma_px)


def band_halfwidth(geom: RectifiedGeometry, f: SelfcalFit, ul: np.ndarray, vl: np.ndarray, ud: np.ndarray,
                   confidence: float = 0.95, weighted_c: bool = False) -> np.ndarray:
    """sigma_p = beta sqrt(RSS/nu (1 + c)), px, at left pixels (..., M) with
    disparities ud; beta = t_inv(1 - alpha/2, nu), alpha = 1 - confidence.
    c = g Sigma_u g' with the unweighted covariance (spec); weighted_c=True
    uses the paper's weighted form c = sigma^2 g Sigma_u g' (for Table 1)."""
    from scipy import stats  # imported where used: slow to import, and the API server never needs it
    _, g = predict_vr(geom, f.phi, ul, vl, ul - ud, with_jacobian=True)
    c = np.sum((g @ f.cov_u) * g, axis=-1)
    if weighted_c:
        c = c * f.sigma_px**2
    beta = stats.t.ppf(1.0 - (1.0 - confidence) / 2.0, f.nu)
    s2 = (f.rss / f.nu)[..., None]
    return beta * np.sqrt(s2 * (1.0 + c))


def surface_grid(geom: RectifiedGeometry, n: int = 25) -> tuple[np.ndarray, np.ndarray]:
    """(n*n,) u and v of a uniform n x n grid over the whole left image, px."""
    w, h = geom.imagersize
    gu, gv = np.meshgrid(np.linspace(0, w - 1, n), np.linspace(0, h - 1, n))
    return gu.ravel(), gv.ravel()


def prediction_surface(geom: RectifiedGeometry, f: SelfcalFit, disparity_px: np.ndarray | float,
                       n: int = 25, confidence: float = 0.95, weighted_c: bool = False) -> np.ndarray:
    """(..., n, n) band half-width over the left image (rows = v), px, at a
    nominal disparity (scalar or (...,) per run)."""
    gu, gv = surface_grid(geom, n)
    batch = f.phi.shape[:-1]
    gu_b = np.broadcast_to(gu, batch + gu.shape)
    gv_b = np.broadcast_to(gv, batch + gv.shape)
    ud = np.broadcast_to(np.asarray(disparity_px, float)[..., None], batch + gu.shape)
    s = band_halfwidth(geom, f, gu_b, gv_b, ud, confidence, weighted_c)
    return s.reshape(batch + (n, n))


def mpe(surface: np.ndarray) -> np.ndarray:
    """Maximum predicted error (...), px, of (..., n, n) surfaces."""
    return np.max(surface, axis=(-1, -2))

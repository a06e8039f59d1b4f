"""How well the views fix a solve's intrinsics, and the weak prior used when
they do not.

:func:`focal_rel_stdev` is the 1-sigma relative uncertainty of fx from the
solve's own Jacobian (the linearised covariance sigma^2 (J^T J)^-1 of the
packed state, sigma^2 estimated from the board residuals). Real datasets
fix fx to 0.1-0.6 %; a handful of similar views of a board leave a ridge
along which the focal length trades off against the board distance and the
principal point (5 ChArUco views: 13 %).

:func:`solve_with_priors` re-solves an mrcal problem with three extra
measurements: sigma_px (fx / fy - 1) / SQUARE_PIXEL_SIGMA (pixels are square
to far better than 1 % on real sensors) and sigma_px (c - centre) /
(CENTRE_SIGMA size) for cx and cy (principal points sit within a few % of
the image centre). On a flat ridge these weak priors pick the point instead
of the seed or the regulariser. They are only used when the unconstrained
attempts are all ill-conditioned or implausible (calib.mono.reseed); how the
result moves with the two sigmas is measured in docs/solve_checks.md.
"""
from __future__ import annotations

from typing import Any

import mrcal
import numpy as np

from calib.errors import SolveError

ILL_CONDITIONED_FX = 0.02  # relative 1-sigma fx uncertainty above which a solve is ill-conditioned
SQUARE_PIXEL_SIGMA = 0.01  # prior 1-sigma of fx/fy - 1
CENTRE_SIGMA = 0.05  # prior 1-sigma of (cx, cy) - image centre, as a fraction of (width, height)


def _packed_scale(inputs: dict[str, Any], b: np.ndarray) -> np.ndarray:
    """Per packed-state element, the factor unpacked = packed * factor."""
    ones = np.ones_like(b)
    mrcal.unpack_state(ones, **inputs)
    return ones


def _prior_rows(inputs: dict[str, Any], b: np.ndarray, scale: np.ndarray, sigma_px: float,
                sigma_ratio: float, icam: int = 0, sigma_centre: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(residuals (1 or 3,), jacobian (., Nstate)) of the square-pixel prior
    (and of the principal-point prior when sigma_centre, a fraction of the
    image size, is given)."""
    i0 = mrcal.state_index_intrinsics(icam, **inputs)
    fx, fy = b[i0] * scale[i0], b[i0 + 1] * scale[i0 + 1]
    k = sigma_px / sigma_ratio
    rows = 1 if sigma_centre is None else 3
    J = np.zeros((rows, len(b)))
    r = np.zeros(rows)
    J[0, i0] = k / fy * scale[i0]
    J[0, i0 + 1] = -k * fx / fy**2 * scale[i0 + 1]
    r[0] = k * (fx / fy - 1.0)
    if sigma_centre is not None:
        w, h = inputs["imagersizes"][icam]
        for j, size in ((2, w), (3, h)):
            kc = sigma_px / (sigma_centre * float(size))
            r[j - 1] = kc * (b[i0 + j] * scale[i0 + j] - (float(size) - 1) / 2)
            J[j - 1, i0 + j] = kc * scale[i0 + j]
    return r, J


def board_noise_px(inputs: dict[str, Any]) -> float:
    """RMS (px per coordinate) of the board residuals of the current state."""
    _b, x, _J, _f = mrcal.optimizer_callback(**inputs, no_jacobian=True, no_factorization=True)
    nm = mrcal.num_measurements_boards(**inputs)
    obs_w = inputs["observations_board"][..., 2].ravel()
    used = np.repeat(obs_w > 0, 2)[:nm]
    r = x[:nm][used]
    return float(np.sqrt(np.mean(r * r))) if len(r) else 1.0


def focal_rel_stdev(inputs: dict[str, Any], icam: int = 0, *, prior_sigma_ratio: float | None = None,
                    prior_sigma_centre: float | None = None) -> float:
    """1-sigma uncertainty of fx / fx of camera ``icam`` from the linearised
    covariance of the solved problem (including the priors of
    :func:`solve_with_priors` when their sigmas are given). NaN when it
    cannot be computed, or when the solve does not optimise the core (a
    splined model's core is held fixed)."""
    if not inputs.get("do_optimize_intrinsics_core", True):
        return float("nan")
    try:
        b, x, J, _f = mrcal.optimizer_callback(**inputs, no_factorization=True)
    except Exception:  # noqa: BLE001 - mrcal raises bare Exceptions; no figure then
        return float("nan")
    Jd = J.toarray()
    nm = mrcal.num_measurements_boards(**inputs)
    obs_w = inputs["observations_board"][..., 2].ravel()
    n_used = int(np.count_nonzero(obs_w > 0)) * 2
    s2 = float(np.sum(x[:nm] ** 2)) / max(1, n_used - Jd.shape[1])
    scale = _packed_scale(inputs, b)
    if prior_sigma_ratio is not None:
        _r, Jp = _prior_rows(inputs, b, scale, float(np.sqrt(s2)), prior_sigma_ratio, icam,
                             sigma_centre=prior_sigma_centre)
        Jd = np.vstack((Jd, Jp))
    # pseudo-inverse by eigen-decomposition: a near-singular JtJ gives a huge
    # (not a negative or NaN) variance along the ridge
    w, V = np.linalg.eigh(Jd.T @ Jd)
    w = np.maximum(w, w.max() * 1e-15)
    i0 = mrcal.state_index_intrinsics(icam, **inputs)
    var = float(np.sum(V[i0] ** 2 / w)) * s2
    fx = float(inputs["intrinsics"][icam][0])
    return float(np.sqrt(var) * abs(scale[i0]) / abs(fx)) if fx else float("nan")


def solve_with_priors(inputs: dict[str, Any], *, sigma_ratio: float = SQUARE_PIXEL_SIGMA,
                      sigma_centre: float | None = CENTRE_SIGMA, max_nfev: int = 400) -> dict[str, Any]:
    """Minimise mrcal's cost plus two weak priors, square pixels (fx / fy - 1
    ~ N(0, sigma_ratio^2)) and a principal point near the image centre
    ((c - centre) / size ~ N(0, sigma_centre^2); None: no such prior), from
    the current state of ``inputs`` (solved in place: intrinsics, poses,
    warp). The outliers already marked in observations_board stay out; no
    further outlier rejection. The priors are weighed against the board
    residuals' current RMS. Returns {"sigma_px", "sigma_ratio",
    "sigma_centre", "nfev", "cost"}. Raises SolveError."""
    from scipy.optimize import least_squares  # imported where used: scipy.optimize is slow to import
    sigma_px = board_noise_px(inputs)
    b0 = mrcal.optimizer_callback(**inputs, no_jacobian=True, no_factorization=True)[0]
    scale = _packed_scale(inputs, b0)

    def fun(b: np.ndarray) -> np.ndarray:
        mrcal.ingest_packed_state(b, **inputs)
        _b, x, _J, _f = mrcal.optimizer_callback(**inputs, no_jacobian=True, no_factorization=True)
        r, _Jp = _prior_rows(inputs, b, scale, sigma_px, sigma_ratio, sigma_centre=sigma_centre)
        return np.concatenate((x, r))

    def jac(b: np.ndarray) -> np.ndarray:
        mrcal.ingest_packed_state(b, **inputs)
        _b, _x, J, _f = mrcal.optimizer_callback(**inputs, no_factorization=True)
        _r, Jp = _prior_rows(inputs, b, scale, sigma_px, sigma_ratio, sigma_centre=sigma_centre)
        return np.vstack((J.toarray(), Jp))

    try:
        sol = least_squares(fun, b0, jac=jac, method="lm", max_nfev=max_nfev, xtol=1e-10, ftol=1e-10)
    except Exception as e:
        raise SolveError(f"prior-constrained solve failed: {e}") from e
    mrcal.ingest_packed_state(sol.x, **inputs)
    if not np.all(np.isfinite(inputs["intrinsics"])):
        raise SolveError("prior-constrained solve diverged (non-finite intrinsics)")
    return {"sigma_px": sigma_px, "sigma_ratio": sigma_ratio, "sigma_centre": sigma_centre,
            "nfev": int(sol.nfev), "cost": float(2 * sol.cost)}

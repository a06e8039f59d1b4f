"""A small dense Levenberg-Marquardt solver for the few-parameter fits done
on every job (the lens refits of the export fidelity figures): importing
``scipy.optimize`` costs ~0.3 s of CPU, which the first job of every worker
process paid for fits of 8-12 parameters. MINPACK's method (``lmder``):
Marquardt's scaling by the columns of J, steps accepted when they lower the
cost, forward differences when no Jacobian is given; same stopping rules as
``scipy.optimize.least_squares(method="lm")`` with its default tolerances.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Residuals = Callable[[np.ndarray], np.ndarray]


@dataclass
class LeastSquaresResult:
    """x: the solution (n,); cost: 0.5 |r(x)|^2; nfev: residual evaluations."""

    x: np.ndarray
    cost: float
    nfev: int
    success: bool


def _forward_jacobian(fun: Residuals, x: np.ndarray, r: np.ndarray) -> np.ndarray:
    eps = np.sqrt(np.finfo(float).eps)
    J = np.empty((r.size, x.size))
    for j in range(x.size):
        h = eps * max(abs(x[j]), 1.0)
        xp = x.copy()
        xp[j] += h
        J[:, j] = (fun(xp) - r) / h
    return J


def levenberg_marquardt(fun: Residuals, x0: np.ndarray, jac: Callable[[np.ndarray], np.ndarray] | None = None, *,
                        max_nfev: int = 4000, ftol: float = 1e-8, xtol: float = 1e-8,
                        gtol: float = 1e-8) -> LeastSquaresResult:
    """Minimise 0.5 |fun(x)|^2 from x0 (n,). fun returns residuals (m,), jac
    their Jacobian (m, n) (forward differences when None). Stops when a step
    lowers the cost by less than ``ftol`` relative, moves x by less than
    ``xtol`` relative, or the scaled gradient is below ``gtol``."""
    x = np.asarray(x0, dtype=float).copy()
    r = fun(x)
    nfev = 1
    cost = 0.5 * float(r @ r)
    lam = 1e-3
    while nfev < max_nfev:
        J = jac(x) if jac is not None else _forward_jacobian(fun, x, r)
        if jac is None:
            nfev += x.size
        g = J.T @ r
        A = J.T @ J
        d = np.maximum(np.diag(A), 1e-300)
        if np.max(np.abs(g) / np.sqrt(d)) <= gtol * max(np.sqrt(2.0 * cost), 1e-300):
            return LeastSquaresResult(x, cost, nfev, True)
        while nfev < max_nfev:
            try:
                step = np.linalg.solve(A + lam * np.diag(d), -g)
            except np.linalg.LinAlgError:
                cn = np.inf  # a singular system: damp more, as for a rejected step
            else:
                xn = x + step
                rn = fun(xn)
                nfev += 1
                cn = 0.5 * float(rn @ rn) if np.all(np.isfinite(rn)) else np.inf
            if cn < cost:
                small_step = np.linalg.norm(step) <= xtol * (np.linalg.norm(x) + xtol)
                small_gain = cost - cn <= ftol * cost
                x, r, cost = xn, rn, cn
                lam = max(lam / 10.0, 1e-12)
                if small_step or small_gain:
                    return LeastSquaresResult(x, cost, nfev, True)
                break
            lam *= 10.0
            if lam > 1e16:
                return LeastSquaresResult(x, cost, nfev, True)  # no step lowers the cost: at the minimum
    return LeastSquaresResult(x, cost, nfev, False)

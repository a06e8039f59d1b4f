"""The chi-square and Student-t functions the quality stage needs, in plain
Python: importing ``scipy.stats`` costs ~0.6 s of CPU, which the first job of
every worker process (and every ``calsvc calibrate``) paid for three numbers.

Regularised incomplete gamma and beta functions by their series and continued
fractions (Numerical Recipes 3rd ed., 6.2 and 6.4; modified Lentz), quantiles
by safeguarded Newton steps on a bracket. Checked against ``scipy.stats`` to a
relative 1e-10 over the degrees of freedom a calibration produces (1 to 1e6):
tests/quality/test_distributions.py.
"""
from __future__ import annotations

import math

_EPS = 1e-16
_TINY = 1e-300
_MAX_ITER = 1_000_000  # the series need ~sqrt(a) terms: a = 5e5 (1e6 dof) converges in a few thousand


def _gamma_prefactor(a: float, x: float) -> float:
    """x^a e^-x / Gamma(a)."""
    return math.exp(a * math.log(x) - x - math.lgamma(a))


def _lentz_step(a_n: float, b_n: float, c: float, d: float) -> tuple[float, float, float]:
    """One step of the modified Lentz method for the continued fraction
    b0 + a1 / (b1 + a2 / (b2 + ...)): (C_n, D_n, the factor C_n D_n)."""
    d = b_n + a_n * d
    d = _TINY if abs(d) < _TINY else d
    c = b_n + a_n / c
    c = _TINY if abs(c) < _TINY else c
    d = 1.0 / d
    return c, d, c * d


def _gamma_p_series(a: float, x: float) -> float:
    """Regularised lower incomplete gamma P(a, x) by its series (x < a + 1)."""
    ap, term = a, 1.0 / a
    total = term
    for _ in range(_MAX_ITER):
        ap += 1.0
        term *= x / ap
        total += term
        if abs(term) < abs(total) * _EPS:
            break
    return total * _gamma_prefactor(a, x)


def _gamma_q_fraction(a: float, x: float) -> float:
    """Regularised upper incomplete gamma Q(a, x) by its continued fraction (x >= a + 1)."""
    b = x + 1.0 - a
    c = 1.0 / _TINY
    d = 1.0 / b
    h = d
    for i in range(1, _MAX_ITER):
        b += 2.0
        c, d, delta = _lentz_step(-i * (i - a), b, c, d)
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return h * _gamma_prefactor(a, x)


def chi2_cdf(x: float, k: float) -> float:
    """P(X <= x) for X ~ chi-square with k degrees of freedom."""
    if x <= 0.0:
        return 0.0
    a, y = 0.5 * k, 0.5 * x
    return _gamma_p_series(a, y) if y < a + 1.0 else 1.0 - _gamma_q_fraction(a, y)


def chi2_sf(x: float, k: float) -> float:
    """P(X > x) for X ~ chi-square with k degrees of freedom (the p-value of a
    fit's chi-square; accurate in the far tail, not computed as 1 - cdf)."""
    if x <= 0.0:
        return 1.0
    a, y = 0.5 * k, 0.5 * x
    return 1.0 - _gamma_p_series(a, y) if y < a + 1.0 else _gamma_q_fraction(a, y)


def chi2_pdf(x: float, k: float) -> float:
    if x <= 0.0:
        return 0.0
    a = 0.5 * k
    return math.exp((a - 1.0) * math.log(x) - 0.5 * x - a * math.log(2.0) - math.lgamma(a))


def chi2_ppf(p: float, k: float) -> float:
    """The x with chi2_cdf(x, k) = p, 0 < p < 1."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"chi2_ppf needs 0 < p < 1, got {p}")
    if k == 2.0:
        return -2.0 * math.log1p(-p)  # exact: the 2-dof chi-square is an exponential
    return _solve_increasing(lambda x: chi2_cdf(x, k) - p, lambda x: chi2_pdf(x, k), max(k, 1.0))


def _beta_fraction(a: float, b: float, x: float) -> float:
    """The continued fraction of the regularised incomplete beta function."""
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    d = _TINY if abs(d) < _TINY else d
    d = 1.0 / d
    h = d
    for m in range(1, _MAX_ITER):
        m2 = 2 * m
        c, d, delta = _lentz_step(m * (b - m) * x / ((qam + m2) * (a + m2)), 1.0, c, d)  # the even step
        h *= delta
        c, d, delta = _lentz_step(-(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)), 1.0, c, d)  # the odd step
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return h


def beta_inc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta I_x(a, b), 0 <= x <= 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                     + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _beta_fraction(a, b, x) / a
    return 1.0 - front * _beta_fraction(b, a, 1.0 - x) / b


def t_sf(t: float, nu: float) -> float:
    """P(T > t) for T ~ Student t with nu degrees of freedom."""
    tail = 0.5 * beta_inc(0.5 * nu, 0.5, nu / (nu + t * t))
    return tail if t >= 0.0 else 1.0 - tail


def t_pdf(t: float, nu: float) -> float:
    return math.exp(math.lgamma(0.5 * (nu + 1.0)) - math.lgamma(0.5 * nu) - 0.5 * math.log(nu * math.pi)
                    - 0.5 * (nu + 1.0) * math.log1p(t * t / nu))


def t_ppf(p: float, nu: float) -> float:
    """The t with P(T <= t) = p for Student t with nu degrees of freedom, 0 < p < 1."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"t_ppf needs 0 < p < 1, got {p}")
    if p < 0.5:
        return -t_ppf(1.0 - p, nu)
    if p == 0.5:
        return 0.0
    q = 1.0 - p
    return _solve_increasing(lambda t: q - t_sf(t, nu), lambda t: t_pdf(t, nu), 2.0, lo=0.0)


def _solve_increasing(f, df, guess: float, lo: float = 0.0) -> float:
    """The root of the increasing f on (lo, inf): a bracket grown from
    ``guess``, then Newton steps kept inside the bracket (bisection when a
    step would leave it)."""
    hi = max(guess, lo + 1.0)
    while f(hi) < 0.0:
        lo, hi = hi, 2.0 * hi
        if hi > 1e300:
            return math.inf
    x = 0.5 * (lo + hi) if guess <= lo or guess >= hi else guess
    for _ in range(200):
        fx = f(x)
        if fx == 0.0:
            return x
        if fx < 0.0:
            lo = x
        else:
            hi = x
        d = df(x)
        step = fx / d if d > 0.0 else math.inf
        nx = x - step
        if not lo < nx < hi:
            nx = 0.5 * (lo + hi)
        if abs(nx - x) <= 1e-15 * max(1.0, abs(nx)):
            return nx
        x = nx
    return x

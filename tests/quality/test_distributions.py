"""calib.quality.distributions against scipy.stats (the reference it replaces
on the calibration path: scipy.stats costs ~0.6 s to import)."""
from __future__ import annotations

import math

import pytest
from scipy import stats

from calib.quality.distributions import chi2_cdf, chi2_ppf, chi2_sf, t_ppf, t_sf

# degrees of freedom from 1 to a 250-view, 200-corner calibration's 1e5
DOF = [1, 2, 3, 5, 10, 47, 100, 1000, 5000, 60000, 100000]
REL = 1e-9


@pytest.mark.parametrize("k", DOF)
def test_chi2_tail_and_cdf_match_scipy(k: float) -> None:
    for q in (1e-12, 1e-6, 1e-3, 0.05, 0.3, 0.5, 0.7, 0.95, 0.999, 1 - 1e-9):
        x = float(stats.chi2.ppf(q, k))
        for xx in (x, 0.5 * x, 3.0 * x):
            ref = float(stats.chi2.sf(xx, k))
            if ref > 1e-290:
                assert chi2_sf(xx, k) == pytest.approx(ref, rel=REL), (k, xx)
        assert chi2_cdf(x, k) == pytest.approx(float(stats.chi2.cdf(x, k)), rel=REL), (k, x)
    assert chi2_sf(0.0, k) == 1.0 and chi2_cdf(-1.0, k) == 0.0


@pytest.mark.parametrize("k", [1, 2, 3, 10, 100, 5000])
def test_chi2_quantile_matches_scipy(k: float) -> None:
    for p in (0.01, 0.5, 0.9, 0.95, 0.99, 0.9999):
        assert chi2_ppf(p, k) == pytest.approx(float(stats.chi2.ppf(p, k)), rel=1e-10), (k, p)


@pytest.mark.parametrize("nu", [1, 2, 3, 4, 5, 10, 30, 100, 1000, 3000, 10000, 100000])
def test_student_t_quantile_matches_scipy(nu: float) -> None:
    for p in (0.025, 0.1, 0.6, 0.9, 0.95, 0.975, 0.995, 0.9995, 1 - 1e-9):
        assert t_ppf(p, nu) == pytest.approx(float(stats.t.ppf(p, nu)), rel=1e-10), (nu, p)
        t = float(stats.t.ppf(p, nu))
        assert t_sf(t, nu) == pytest.approx(1.0 - p, rel=1e-8), (nu, p)
    assert t_ppf(0.5, nu) == 0.0


def test_out_of_range_probabilities_are_errors() -> None:
    for bad in (0.0, 1.0, -0.1, math.nan):
        with pytest.raises(ValueError):
            t_ppf(bad, 10)
        with pytest.raises(ValueError):
            chi2_ppf(bad, 3)

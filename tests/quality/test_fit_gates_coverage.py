"""chi2 / p-value, gates and coverage on known inputs."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from calib.errors import ConfigError
from calib.quality.coverage import coverage_from_corners
from calib.quality.fit import fit_statistics
from calib.quality.gates import evaluate_gates


def test_chi2_with_config_sigma():
    rng = np.random.default_rng(0)
    r = rng.normal(scale=0.3, size=20000)
    f = fit_statistics(r, n_params=100, sigma_px=0.3)
    assert f.nu == 19900 and f.sigma_source == "config"
    assert abs(f.reduced_chi2 - 1.0) < 0.03
    assert 0.01 < f.p_value < 0.99
    f2 = fit_statistics(r, n_params=100, sigma_px=0.6)  # over-estimated prior -> chi2_nu ~ 0.25
    assert abs(f2.reduced_chi2 - 0.25) < 0.01 and f2.p_value > 0.999
    f3 = fit_statistics(r, n_params=100, sigma_px=0.2)
    assert f3.p_value < 1e-6
    assert f3.p_value == pytest.approx(stats.chi2.sf(f3.chi2, f3.nu))


def test_estimated_sigma_is_rss_over_nu():
    r = np.array([0.5, -0.5, 0.5, -0.5, 0.5, np.nan])
    f = fit_statistics(r, n_params=1)
    assert f.sigma_source == "estimated" and f.nu == 4
    assert f.sigma_px == pytest.approx(np.sqrt(1.25 / 4))
    assert f.chi2 == pytest.approx(4.0)


def test_gates_pass_fail_and_unavailable():
    v = {"mpe_px": 0.4, "p_value": 0.01, "coverage": 0.95, "uncertainty_max_working_distance": None}
    out = evaluate_gates(v, {"mpe_px": 0.5, "alpha": 0.05, "coverage": 0.9,
                             "uncertainty_px_at_working_distance": 0.3})
    by = {g["name"]: g for g in out["gates"]}
    assert by["mpe_px"]["pass"] and by["coverage"]["pass"]
    assert not by["alpha"]["pass"] and by["alpha"]["value"] == 0.01 and by["alpha"]["threshold"] == 0.05
    assert not by["uncertainty_px_at_working_distance"]["pass"]
    assert out["pass"] is False
    assert evaluate_gates(v, {"mpe_px": 0.5, "coverage": 0.9})["pass"] is True
    with pytest.raises(ConfigError):
        evaluate_gates(v, {"nonsense": 1.0})


def test_coverage_left_half_only():
    rng = np.random.default_rng(1)
    c = np.c_[rng.uniform(0, 639, 5000), rng.uniform(0, 479, 5000)]
    cov = coverage_from_corners(c, (1280, 480))
    assert cov.fraction == pytest.approx(0.5)
    assert cov.counts[:, 5:].sum() == 0
    assert 0.48 < cov.hull_fraction <= 0.5


def test_chi2_gate_not_applicable_without_known_sigma():
    v = {"mpe_px": 0.4, "p_value": 0.5, "reduced_chi2": 1.0}
    out = evaluate_gates(v, {"mpe_px": 0.5, "alpha": 0.05, "reduced_chi2_max": 2.0}, sigma_known=False)
    by = {g["name"]: g for g in out["gates"]}
    for name in ("alpha", "reduced_chi2_max"):
        assert by[name]["applicable"] is False and by[name]["pass"] is None and "sigma_px" in by[name]["why"]
    assert by["mpe_px"]["applicable"] is True and by["mpe_px"]["pass"] is True
    assert out["pass"] is True  # decided by the applicable gates only
    # with sigma known the same p-value is tested, and a bad one fails the verdict
    bad = evaluate_gates({**v, "p_value": 0.001}, {"mpe_px": 0.5, "alpha": 0.05}, sigma_known=True)
    assert bad["pass"] is False and {g["name"]: g["pass"] for g in bad["gates"]}["alpha"] is False
    # only non-applicable gates: nothing was tested, the verdict does not pass
    assert evaluate_gates(v, {"alpha": 0.05}, sigma_known=False)["pass"] is False


@pytest.mark.parametrize("value", [None, float("nan"), float("inf")])
def test_no_gate_with_missing_value_passes(value):
    for name, key in (("mpe_px", "mpe_px"), ("coverage", "coverage"), ("valid_roi_fraction", "valid_roi_fraction"),
                      ("uncertainty_px_at_infinity", "uncertainty_max_infinity")):
        out = evaluate_gates({key: value}, {name: 0.5})
        row = out["gates"][0]
        assert row["applicable"] is True and row["pass"] is False and out["pass"] is False
        assert row["value"] is None  # NaN/inf never reach the document

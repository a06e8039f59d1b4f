"""Every max / fraction of assess_camera is taken over the ROI: checked
against the grids it returns and the pure roi_mask."""
from __future__ import annotations

import numpy as np
import pytest

from calib.config import CalibrationConfig
from calib.errors import ConfigError
from calib.quality.assess import assess_camera
from calib.roi import roi_mask
from calib.testing.quality_synthetic import synthetic_mono

BOARD = "chessboard:10x8:0.05"


@pytest.fixture(scope="module")
def synth():
    return synthetic_mono(nframes=15, seed=5, noise_px=0.3)


def _assess(synth, roi, **kw):
    cfg = CalibrationConfig(board=BOARD, lensmodel="LENSMODEL_OPENCV4", roi=roi, **kw)
    return assess_camera(synth.solution, synth.observations, cfg.board_spec, cfg)


def test_figures_are_maxima_over_the_roi(synth):
    full, fx = _assess(synth, {"kind": "full"})
    roi = {"kind": "circle", "radius_frac": 0.4}
    disc, dx = _assess(synth, roi)
    size = synth.solution.imagersize
    assert disc["roi"] == roi and full["roi"] == {"kind": "full"}
    mask_p = roi_mask(roi, size, dx["prediction_grid_px"])
    assert 0 < mask_p.sum() < mask_p.size and np.array_equal(mask_p, dx["prediction_roi_mask"])
    assert disc["mpe_px"] == pytest.approx(float(dx["prediction_surface"][mask_p].max()))
    assert full["mpe_px"] == pytest.approx(float(fx["prediction_surface"].max()))
    assert disc["mpe_px"] < full["mpe_px"]
    mask_u = roi_mask(roi, size, dx["uncertainty_grid_px"])
    for key, grid in (("working_distance", "uncertainty_working_distance"), ("infinity", "uncertainty_infinity")):
        st = disc["uncertainty_px"][key]
        assert st["max"] == pytest.approx(float(dx[grid][mask_u].max()))
        assert st["median"] == pytest.approx(float(np.median(dx[grid][mask_u])))
        assert st["max"] <= full["uncertainty_px"][key]["max"]
    cells = dx["coverage_in_roi"]
    assert disc["coverage"] == pytest.approx(float(np.mean(dx["coverage_counts"][cells] > 0)))
    assert full["coverage"] == full["coverage_full_image"] == pytest.approx(float(np.mean(fx["coverage_counts"] > 0)))
    # the next view is ranked by the MPE over the ROI, every number finite
    nv = disc["next_view"]
    assert nv["available"] and nv["current_mpe_px"] >= nv["predicted_mpe_px"] > 0
    assert nv["mpe_reduction_px"] == pytest.approx(nv["current_mpe_px"] - nv["predicted_mpe_px"])
    gate = next(g for g in disc["verdict"]["gates"] if g["name"] == "mpe_px")
    assert gate["value"] == disc["mpe_px"]


def test_chi2_gate_applicable_only_with_sigma(synth):
    gates = {"mpe_px": 2.0, "alpha": 0.05}
    est, _ = _assess(synth, {"kind": "full"}, gates=gates)
    known, _ = _assess(synth, {"kind": "full"}, gates=gates, sigma_px=0.3)
    wrong, _ = _assess(synth, {"kind": "full"}, gates=gates, sigma_px=0.1)  # true noise 0.3 px
    a_est = next(g for g in est["verdict"]["gates"] if g["name"] == "alpha")
    a_known = next(g for g in known["verdict"]["gates"] if g["name"] == "alpha")
    a_wrong = next(g for g in wrong["verdict"]["gates"] if g["name"] == "alpha")
    assert a_est["applicable"] is False and a_est["pass"] is None
    assert a_known["applicable"] is True and a_known["pass"] is True
    assert a_wrong["applicable"] is True and a_wrong["pass"] is False and wrong["verdict"]["pass"] is False


def test_polygon_outside_the_image_is_a_config_error(synth):
    w, h = synth.solution.imagersize
    with pytest.raises(ConfigError, match="outside"):
        _assess(synth, {"kind": "polygon", "points_px": [[0, 0], [w + 50, 0], [0, h / 2]]})

"""assess_camera end to end on a synthetic mrcal solve and an OpenCV-like one."""
from __future__ import annotations

import dataclasses

import pytest

from calib.config import CalibrationConfig
from calib.quality.assess import assess_camera
from calib.testing.quality_synthetic import synthetic_mono

KEYS = {"mpe_px", "chi2", "nu", "reduced_chi2", "p_value", "sigma_px", "sigma_source", "uncertainty_px",
        "verdict", "coverage", "working_distance_m", "next_view"}


@pytest.fixture(scope="module")
def synth():
    return synthetic_mono(nframes=15, seed=5, noise_px=0.3)


def test_contract_and_values(synth):
    cfg = CalibrationConfig(board="chessboard:10x8:0.05", lensmodel="LENSMODEL_OPENCV4", sigma_px=0.3,
                            gates={"mpe_px": 0.8, "alpha": 0.05, "coverage": 0.5}, roi={"kind": "full"})
    doc, extras = assess_camera(synth.solution, synth.observations, cfg.board_spec, cfg)
    assert KEYS <= set(doc)
    assert doc["sigma_source"] == "config" and doc["sigma_px"] == 0.3
    # noise 0.3 px per coordinate, prior 0.3: reduced chi2 ~ 1 and a significant fit
    assert abs(doc["reduced_chi2"] - 1.0) < 0.08 and doc["p_value"] > 0.01
    # MPE >= beta * s (1.96 * ~0.3) and not absurdly larger
    assert 1.96 * 0.27 < doc["mpe_px"] < 2.0
    wd = doc["uncertainty_px"]["working_distance"]
    assert wd["median"] <= wd["p95"] <= wd["max"]
    assert doc["uncertainty_px"]["infinity"]["max"] > 0
    assert 0.5 < doc["working_distance_m"] < 2.0  # boards synthesized ~1 m away
    assert {g["name"] for g in doc["verdict"]["gates"]} == {"mpe_px", "alpha", "coverage"}
    assert doc["verdict"]["pass"] == all(g["pass"] for g in doc["verdict"]["gates"] if g["applicable"])
    assert extras["uncertainty_working_distance"].shape == (40, 60)
    assert extras["prediction_surface"].shape == (25, 25)
    assert doc["mpe_px"] == pytest.approx(float(extras["prediction_surface"].max()))
    nv = doc["next_view"]
    assert nv["available"] and nv["predicted_mpe_px"] < nv["current_mpe_px"]


def test_without_optimization_inputs_uncertainty_is_null(synth):
    import mrcal

    bare = mrcal.cameramodel(intrinsics=synth.solution.model.intrinsics(), imagersize=synth.solution.imagersize)
    sol = dataclasses.replace(synth.solution, model=bare, backend="opencv")
    cfg = CalibrationConfig(board="chessboard:10x8:0.05", backend="opencv")
    doc, extras = assess_camera(sol, synth.observations, cfg.board_spec, cfg)
    assert doc["uncertainty_px"] is None and doc["mpe_px"] is None
    assert doc["sigma_source"] == "estimated" and doc["nu"] == 15 * 80 * 2 - (8 + 6 * 15)
    assert doc["verdict"]["pass"] is False  # unavailable figures never pass
    assert "uncertainty_working_distance" not in extras

"""mrcal's valid-intrinsics region (calib.quality.valid_region) through
assess_camera on a synthetic solve with known coverage: it is mrcal's own
answer, it travels in the written .cameramodel, and the ROI fraction and the
sentence in words agree with it."""
from __future__ import annotations

import io

import mrcal
import numpy as np
import pytest

from calib.config import CalibrationConfig
from calib.quality.assess import assess_camera
from calib.quality.valid_region import central_fraction, describe_region, valid_roi_fraction
from calib.testing.quality_synthetic import synthetic_mono

BOARD = "chessboard:10x8:0.05"


@pytest.fixture(scope="module")
def rich():
    """40 views, 1280 x 800: enough data for a non-empty region."""
    return synthetic_mono(nframes=40, seed=5, noise_px=0.3)


def _assess(synth, roi):
    cfg = CalibrationConfig(board=BOARD, lensmodel="LENSMODEL_OPENCV4", roi=roi,
                            gates={"valid_roi_fraction": 0.9, "mpe_px": 1.0})
    return assess_camera(synth.solution, synth.observations, cfg.board_spec, cfg)


def test_region_is_mrcals_and_travels_in_the_model(rich):
    doc, extras = _assess(rich, {"kind": "full"})
    vr = doc["valid_intrinsics_region"]
    contour = np.asarray(vr["contour_px"], float)
    assert contour.shape[0] >= 4 and contour.shape[1] == 2
    # mrcal-calibrate-cameras' computation with its default parameters
    m = rich.solution.model
    oi = m.optimization_inputs()
    x = mrcal.optimizer_callback(**oi, no_jacobian=True)[1]
    sigma = float(np.std(mrcal.measurements_board(oi, x=x).ravel()))
    want = mrcal.calibration._compute_valid_intrinsics_region(m, sigma, 0.5, 1.5 * sigma, 3, 0)
    assert np.array_equal(contour, np.asarray(want, float))
    assert vr["threshold_px"] == pytest.approx(sigma)
    # written with the model, read back by mrcal
    f = io.StringIO()
    m.write(f)
    back = mrcal.cameramodel(io.StringIO(f.getvalue()))
    assert np.array_equal(back.valid_intrinsics_region(), contour)
    w, h = rich.solution.imagersize
    assert mrcal.is_within_valid_intrinsics_region(np.array([(w - 1) / 2, (h - 1) / 2]), back)
    assert not mrcal.is_within_valid_intrinsics_region(np.array([2.0, 2.0]), back)
    assert np.array_equal(extras["valid_intrinsics_region_px"], contour)


def test_roi_fraction_and_words_agree_with_the_region(rich):
    full, _ = _assess(rich, {"kind": "full"})
    contour = np.asarray(full["valid_intrinsics_region"]["contour_px"], float)
    size = rich.solution.imagersize
    r = central_fraction(contour, size)
    assert 0.1 < r < 0.9
    assert f"central {100 * r:.0f} %" in full["valid_intrinsics_region"]["description"]
    # a disc inside the central valid disc is entirely valid; the whole image is not
    inner, _ = _assess(rich, {"kind": "circle", "radius_frac": round(0.8 * r, 3)})
    assert inner["valid_intrinsics_region"]["valid_roi_fraction"] == 1.0
    f_full = full["valid_intrinsics_region"]["valid_roi_fraction"]
    assert 0.05 < f_full < 0.9
    rows = {g["name"]: g for g in full["verdict"]["gates"]}
    assert rows["valid_roi_fraction"]["value"] == f_full and rows["valid_roi_fraction"]["pass"] is False
    rows = {g["name"]: g for g in inner["verdict"]["gates"]}
    assert rows["valid_roi_fraction"]["pass"] is True
    # the ROI fraction is a sampled area: a square region, a quarter of the image
    w, h = size
    sq = np.array([[w / 4, h / 4], [3 * w / 4, h / 4], [3 * w / 4, 3 * h / 4], [w / 4, 3 * h / 4]])
    assert valid_roi_fraction(sq, {"kind": "full"}, size) == pytest.approx(0.25, abs=0.02)
    assert valid_roi_fraction(sq, {"kind": "rect", "xywh_frac": [0.25, 0.25, 0.5, 0.5]}, size) == pytest.approx(
        1.0, abs=0.02)


def test_words_for_empty_and_unknown_regions():
    size = (640, 480)
    corners = np.array([[320.0, 240.0], [5.0, 5.0]])
    text = describe_region(np.zeros((0, 2)), corners, size)
    assert text.startswith("no part of the image is valid")
    assert "top-right, bottom-left and bottom-right corners were never observed" in text
    assert "top-left" not in text  # a corner was seen there
    assert describe_region(None, corners, size, "needs the solve's optimization inputs").startswith(
        "no valid-intrinsics region: needs")
    assert valid_roi_fraction(None, {"kind": "full"}, size) is None


def test_opencv_solve_has_no_region_and_the_gate_fails(rich):
    import dataclasses

    bare = mrcal.cameramodel(intrinsics=rich.solution.model.intrinsics(), imagersize=rich.solution.imagersize)
    sol = dataclasses.replace(rich.solution, model=bare, backend="opencv", extra={})
    cfg = CalibrationConfig(board=BOARD, backend="opencv", gates={"valid_roi_fraction": 0.5})
    doc, _ = assess_camera(sol, rich.observations, cfg.board_spec, cfg)
    assert doc["valid_intrinsics_region"]["contour_px"] is None
    row = doc["verdict"]["gates"][0]
    assert row["value"] is None and row["pass"] is False and doc["verdict"]["pass"] is False
    assert bare.valid_intrinsics_region() is None

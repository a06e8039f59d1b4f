"""Cross-validation of a calibration on synthetic captures whose outcome is
known: views of one camera agree within the predicted bound; views of two
cameras whose lenses differ (interleaved) do not."""
from __future__ import annotations

import mrcal
import numpy as np
import pytest

from calib.config import CalibrationConfig
from calib.mono import solve_mono
from calib.pipeline import run_pipeline_from_observations
from calib.quality.cross_validation import cross_validate, interleaved_halves
from calib.testing.verdict_captures import BOARD, IMAGERSIZE, CaptureSpec, simulate_capture, truth_camera
from report.render import cross_validation_text

SPEC = CaptureSpec(n_views=24, spread=1.0, tilt_deg=35.0, distance_m=0.8, noise_px=0.3,
                   lensmodel="LENSMODEL_OPENCV8", seed=5)


def solver(board):
    """The job's solve of a half (calib.pipeline passes the same)."""
    return lambda half: solve_mono(half, board, SPEC.lensmodel, "mrcal", IMAGERSIZE)


@pytest.fixture(scope="module")
def one_camera():
    views, _poses, board = simulate_capture(SPEC, truth_camera())
    return views, board, solve_mono(views, board, SPEC.lensmodel, "mrcal", IMAGERSIZE)


def test_interleaved_halves_alternate() -> None:
    a, b = interleaved_halves(list(range(7)))  # type: ignore[arg-type]
    assert a == [0, 2, 4, 6] and b == [1, 3, 5]


def test_views_of_one_camera_agree(one_camera) -> None:
    views, board, sol = one_camera
    cv = cross_validate(sol, views, solver(board), 0.8)
    assert cv["available"] and cv["halves"] == [12, 12]
    assert cv["points_compared"] >= 200  # the observed middle of the image
    assert cv["agreement"] >= 0.95 and cv["pass"] is True
    # two halves of 0.3 px data: sub-pixel apart, well inside the bound
    assert cv["diff_px"]["max"] < 0.5
    assert cv["diff_px"]["median"] < cv["bound_px"]["median"]
    text, ok = cross_validation_text(cv)
    assert ok is True and "None" not in text and "nan" not in text and "12 and 12 views" in text


def test_views_of_two_lenses_disagree(one_camera) -> None:
    views, board, _ = one_camera
    lm, intr = truth_camera().intrinsics()
    intr = intr.copy()
    intr[4] += 0.06  # k1: a different lens, the same framing
    other_views, _, _ = simulate_capture(SPEC, mrcal.cameramodel(intrinsics=(lm, intr), imagersize=IMAGERSIZE))
    mixed = [other_views[i] if i % 2 else views[i] for i in range(len(views))]
    sol = solve_mono(mixed, board, SPEC.lensmodel, "mrcal", IMAGERSIZE, reseed=False)
    cv = cross_validate(sol, mixed, solver(board), 0.8)
    assert cv["available"] and cv["points_compared"] > 0
    assert cv["agreement"] < 0.95 and cv["pass"] is False
    assert cv["diff_px"]["max"] > cv["bound_px"]["max"]


def test_pipeline_adds_cross_validation_only_when_asked(one_camera) -> None:
    views, _board, _ = one_camera
    base = dict(board=BOARD, lensmodel=SPEC.lensmodel, subset={"method": "none"})
    doc = run_pipeline_from_observations(CalibrationConfig(**base, cross_validate=True), [views]).document
    cv = doc["cameras"][0]["quality"]["cross_validation"]
    assert cv["available"] and cv["pass"] is True
    assert doc["config"]["cross_validate"] is True
    plain = run_pipeline_from_observations(CalibrationConfig(**base), [views[:8]]).document
    assert "cross_validation" not in plain["cameras"][0]["quality"]


def test_too_few_views_is_not_available() -> None:
    spec = CaptureSpec(5, 1.0, 35.0, 0.8, 0.3, "LENSMODEL_OPENCV8", 9)
    views, _, board = simulate_capture(spec, truth_camera())
    sol = solve_mono(views, board, spec.lensmodel, "mrcal", IMAGERSIZE)
    cv = cross_validate(sol, views, solver(board), 0.8)
    assert cv == {"available": False, "reason": "5 views: each half needs at least 3"}
    assert np.isfinite(len(cross_validation_text(cv)[0]))

"""The bench's known-truth measure of a calibration's error
(calib.testing.verdict_captures) and one capture through bench_verdict."""
from __future__ import annotations

import dataclasses

import numpy as np

from calib.quality.uncertainty import image_grid
from calib.testing.verdict_captures import (
    IMAGERSIZE,
    CaptureSpec,
    simulate_capture,
    true_roi_error,
    truth_camera,
)
from calib.testing.verdict_profiles import Candidate, profile_verdict, run_capture
from calib.types import CameraSolution


def _as_solution(intrinsics: np.ndarray, poses: dict[str, np.ndarray]) -> CameraSolution:
    return CameraSolution(lensmodel="LENSMODEL_OPENCV8", intrinsics=intrinsics, imagersize=IMAGERSIZE, rms_px=0.0,
                          per_view_rms_px={}, residuals={}, outlier_mask={}, rt_cam_board=dict(poses),
                          model=None, backend="mrcal")


def test_true_error_is_zero_for_the_truth_and_one_px_for_a_shifted_centre() -> None:
    truth = truth_camera()
    spec = CaptureSpec(6, 1.0, 30.0, 0.8, 0.3, "LENSMODEL_OPENCV8", 3)
    _views, poses, _board = simulate_capture(spec, truth)
    q = image_grid(IMAGERSIZE, 25, 25)
    intr = truth.intrinsics()[1].copy()
    for distance in (0.8, None):
        assert np.max(true_roi_error(truth, _as_solution(intr, poses), poses, q, distance)) < 1e-6
    shifted = intr.copy()
    shifted[2] += 1.0  # cx one pixel off, poses exact: every projection moves by 1 px
    e = true_roi_error(truth, _as_solution(shifted, poses), poses, q, 0.8)
    np.testing.assert_allclose(e, 1.0, atol=1e-6)


def test_a_capture_through_the_job_path_is_judged_against_its_truth() -> None:
    good = CaptureSpec(24, 1.0, 35.0, 0.8, 0.2, "LENSMODEL_OPENCV8", 11)
    central = dataclasses.replace(good, n_views=8, spread=0.05, seed=12)
    rec_good, rec_central = run_capture(good.as_dict()), run_capture(central.as_dict())
    # the whole image seen at 0.2 px noise: the truth is sub-pixel over the middle
    assert rec_good["truth"]["circle:0.75"] < 0.5
    # boards only in the centre: the image corners are extrapolated, truly wrong
    assert rec_central["truth"]["full"] > 2.0
    full = Candidate("full", {"mpe_px": 1.0})
    centre = Candidate("circle:0.5", {"mpe_px": 1.0})
    assert profile_verdict(rec_good, Candidate("circle:0.75", {"mpe_px": 1.0})) == (
        True, rec_good["truth"]["circle:0.75"])
    assert profile_verdict(rec_central, full)[0] is False
    # over the full ROI the MPE sees the extrapolation as the truth does
    assert rec_central["figures"]["full"]["mpe_px"] > 2.0
    assert profile_verdict(rec_central, centre)[1] < rec_central["truth"]["full"]


def test_a_candidate_profile_judges_as_the_job_does_with_that_roi_and_gates() -> None:
    spec = CaptureSpec(16, 0.5, 30.0, 0.9, 0.25, "LENSMODEL_OPENCV8", 21)
    roi, gates = {"kind": "circle", "radius_frac": 0.75}, {"mpe_px": 1.0, "uncertainty_px_at_working_distance": 0.25}
    rec = run_capture(spec.as_dict(), {"roi": roi, "gates": gates})
    cand = Candidate("circle:0.75", gates)
    assert profile_verdict(rec, cand)[0] == rec["document_verdict"]
    assert abs(rec["figures"]["circle:0.75"]["mpe_px"] - rec["document_mpe_px"]) < 1e-9

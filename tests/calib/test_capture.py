"""calib.capture on known truth: the frame checks measure what they claim,
the warm incremental solve lands where a cold solve of the same views does,
and the next pose asked for is one the operator can show."""
from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest

from calib.boards import parse_board
from calib.capture.frame_checks import FrameLimits, edge_blur_px, pose_change, pose_changes
from calib.capture.next_pose import fits
from calib.capture.session import CaptureSession
from calib.config import CalibrationConfig
from calib.mono.mrcal_solve import calibrate_mrcal
from calib.testing.synthetic import board_poses, render_view, synthetic_views, truth_model
from calib.types import ViewObservation

BOARD = "chessboard:10x7:0.03"


def _fed_session(lensmodel: str, n: int, seed: int, noise_px: float,
                 **config: Any) -> tuple[CaptureSession, list[ViewObservation], Any]:
    """A capture session on the 640x480 truth model of ``lensmodel`` fed ``n``
    synthetic views one at a time: (session, the views, the truth model)."""
    model = truth_model(lensmodel, (640, 480))
    views, _ = synthetic_views(model, parse_board(BOARD), n, seed=seed, noise_px=noise_px)
    s = CaptureSession(CalibrationConfig(board=BOARD, **config))
    for v in views:
        s.add_views([v])
    return s, views, model


def test_edge_blur_measures_the_gaussian_applied() -> None:
    board = parse_board(BOARD)
    model = truth_model("LENSMODEL_OPENCV4", (1280, 960))
    rt = board_poses(model, board, 1, seed=2)[0]
    img, q = render_view(model, board, rt, 1, blur_sigma_px=0.0, noise_grey=0.5)
    sharp = edge_blur_px(img, q)
    assert sharp < 1.2  # the measure's floor (the 3x3 Sobel) is ~0.8 px
    for sigma in (2.0, 3.0, 4.0):
        b = edge_blur_px(cv2.GaussianBlur(img, (0, 0), sigma), q)
        # the floor adds in quadrature
        assert b == pytest.approx(np.hypot(sigma, sharp), rel=0.2), (sigma, b)


def test_partial_and_too_close_are_refused() -> None:
    board = parse_board(BOARD)
    model = truth_model("LENSMODEL_OPENCV4", (640, 480))
    views, _ = synthetic_views(model, board, 3, seed=4, noise_px=0.1)
    s = CaptureSession(CalibrationConfig(board=BOARD), FrameLimits(min_corner_fraction=0.5, min_pose_change=0.03))
    assert s.add_views([views[0]]).accepted
    shifted = ViewObservation("near", views[0].imagersize, views[0].corners_px + 5.0)  # 5 px = 0.6 % of the diagonal
    a = s.add_views([shifted])
    assert not a.accepted and a.reason == "too_close"
    assert a.checks[0].pose_change == pytest.approx(np.hypot(5, 5) / np.hypot(640, 480), rel=1e-9)
    half = views[1].corners_px.copy()
    half[: board.n_corners * 6 // 10] = np.nan
    a = s.add_views([ViewObservation("half", views[1].imagersize, half)])
    assert not a.accepted and a.reason == "partial" and a.checks[0].seen == pytest.approx(0.4, abs=0.02)
    assert s.add_views([views[1]]).accepted and s.views == 2
    assert s.state()["rejected"] == {"too_close": 1, "partial": 1}


def test_pose_changes_vectorised_equals_pose_change() -> None:
    rng = np.random.default_rng(0)
    held = rng.uniform(0, 600, (5, 70, 2))
    held[1, :10] = np.nan
    cands = rng.uniform(0, 600, (7, 70, 2))
    cands[2, 5:20] = np.nan
    want = [pose_change(c, list(held), (640, 480)) for c in cands]
    np.testing.assert_allclose(pose_changes(cands, held, (640, 480)), want, rtol=1e-12)


def test_warm_incremental_solve_matches_cold_solve() -> None:
    board = parse_board(BOARD)
    s, views, model = _fed_session("LENSMODEL_OPENCV8", 14, seed=5, noise_px=0.2, subset={"method": "none"})
    held = s.cameras[0].views
    assert s.views == len(held) >= 12  # random poses: one may be refused as too close
    warm = s.cameras[0].solution
    cold = calibrate_mrcal(held, board, "LENSMODEL_OPENCV8", (640, 480))
    # the same optimum: focal and centre agree far inside their uncertainty (~1 px here)
    np.testing.assert_allclose(warm.intrinsics[:4], cold.intrinsics[:4], atol=0.05)
    assert warm.rms_px == pytest.approx(cold.rms_px, rel=1e-3)
    true = model.intrinsics()[1]
    assert abs(warm.intrinsics[0] / true[0] - 1) < 0.01


def test_live_assessment_agrees_with_the_jobs() -> None:
    """The live state's cheaper assessment (coarser uncertainty grid, no
    valid-intrinsics region unless a gate asks for it) gives the job's
    MPE exactly and its uncertainty maximum to within a few %."""
    from calib.quality.assess import assess_camera

    board = parse_board(BOARD)
    s, views, _ = _fed_session("LENSMODEL_OPENCV8", 10, seed=6, noise_px=0.2, subset={"method": "none"})
    cfg = s.config
    cam = s.cameras[0]
    assert cam.quality is not None and cam.solution is not None and cam.views
    full, _ = assess_camera(cam.solution, cam.views, board, cfg)
    live = cam.quality
    assert live["mpe_px"] == pytest.approx(full["mpe_px"], rel=1e-9)
    u_live = live["uncertainty_px"]["working_distance"]["max"]
    u_full = full["uncertainty_px"]["working_distance"]["max"]
    assert u_live == pytest.approx(u_full, rel=0.05)
    assert live["valid_intrinsics_region"]["contour_px"] is None
    assert full["valid_intrinsics_region"]["contour_px"] is not None
    assert live["verdict"]["pass"] == full["verdict"]["pass"]
    # a gate on the valid region: the live state computes it
    s2 = CaptureSession(CalibrationConfig(board=BOARD, subset={"method": "none"},
                                          gates={"mpe_px": 1.5, "valid_roi_fraction": 0.5}))
    for v in views:
        s2.add_views([v])
    q2 = s2.cameras[0].quality
    assert q2 is not None and q2["valid_intrinsics_region"]["contour_px"] is not None


def test_next_pose_fits_the_image_and_is_new() -> None:
    board = parse_board(BOARD)
    model = truth_model("LENSMODEL_OPENCV4", (640, 480))
    views, _ = synthetic_views(model, board, 8, seed=6, noise_px=0.1)
    s = CaptureSession(CalibrationConfig(board=BOARD, lensmodel="LENSMODEL_OPENCV4"))
    for v in views:  # fed by hand: the proposal is checked after every view
        s.add_views([v])
        np_ = s.state()["next_pose"]
        assert np_ is not None and len(np_["outline_px"]) == 4
        assert fits(np.array(np_["outline_px"]), (640, 480))
    assert np_["source"] == "guidance" and np_["predicted_mpe_px"] < np_["current_mpe_px"]
    # the board at the proposed pose, seen through the current model: whole, and not a held pose
    from calib.capture.next_pose import board_pixels

    sol = s.cameras[0].solution
    q = board_pixels(np.array(np_["rt_cam_board"]), sol.lensmodel, sol.intrinsics, board)
    assert fits(q, (640, 480), margin=0.0)
    assert pose_change(q, [v.corners_px for v in s.cameras[0].views], (640, 480)) >= 0.03


def test_batched_candidate_ranking_equals_guidance_one_by_one() -> None:
    """The next-pose ranking's batched what-if update and coverage count give
    guidance's one-view-at-a-time figures (calib.quality.guidance)."""
    from calib.capture.candidates import _predicted_maxima
    from calib.capture.next_pose import new_cells, new_cells_many
    from calib.quality.guidance import _view_information
    from calib.quality.prediction import grid_gradients, student_beta, surface_from_gradients
    from calib.testing.synthetic import project_corners

    board = parse_board(BOARD)
    s, _, model = _fed_session("LENSMODEL_OPENCV8", 8, seed=8, noise_px=0.2, subset={"method": "none"})
    cam = s.cameras[0]
    assert cam.extras is not None and cam.quality is not None
    ctx = cam.extras["uncertainty_context"]
    rts = board_poses(model, board, 12, seed=9)
    rts[3, 5] = -1.0  # behind the camera: no update
    ni = ctx.n_intr_state
    r0 = ctx.cov_info_r
    yg = grid_gradients(ctx, 1.0, 9).reshape(-1, 2, r0.shape[0])
    s2, beta = 0.04, student_beta(0.05, 500)
    got = _predicted_maxima(ctx, board, rts, r0, r0[:, :ni], r0[:ni, :ni], yg, s2, beta)
    for i, rt in enumerate(rts):
        di = _view_information(ctx, board, rt)
        if di is None:
            assert np.isnan(got[i])
            continue
        r_new = r0 - r0[:, :ni] @ di @ np.linalg.solve(np.eye(ni) + r0[:ni, :ni] @ di, r0[:, :ni].T)
        assert got[i] == pytest.approx(float(np.nanmax(surface_from_gradients(yg, r_new, s2, beta))), rel=1e-9)
    assert np.isnan(got[3]) and np.isfinite(got).sum() >= 10
    counts = np.asarray(cam.extras["coverage_counts"])
    qs = np.array([project_corners(model, board, rt) for rt in np.delete(rts, 3, axis=0)])
    want = [new_cells(q, counts, (640, 480)) for q in qs]
    assert new_cells_many(qs, counts, (640, 480)).tolist() == want and max(want) > 0


def test_warm_refine_keeps_carried_outliers_out() -> None:
    """refine_mrcal's outliers0: the corners given start (and stay)
    rejected and are reported as outliers; one warm optimisation with the
    warp lands next to the cold staged solve."""
    from calib.mono.mrcal_solve import refine_mrcal, solution_from_inputs

    board = parse_board(BOARD)
    model = truth_model("LENSMODEL_OPENCV8", (640, 480))
    views, _ = synthetic_views(model, board, 10, seed=11, noise_px=0.2)
    cold = calibrate_mrcal(views, board, "LENSMODEL_OPENCV8", (640, 480))
    out0 = np.zeros((len(views), board.n_corners), bool)
    out0[2, [0, 7, 30]] = True
    rts = np.array([cold.rt_cam_board[v.name] for v in views])
    inputs, wb = refine_mrcal(views, board, (640, 480), cold.intrinsics, rts, ["LENSMODEL_OPENCV8"],
                              calobject_warp0=np.array(cold.extra["calobject_warp_m"]), outliers0=out0)
    warm = solution_from_inputs(inputs, wb, views, board, (640, 480))
    assert warm.outlier_mask[views[2].name][[0, 7, 30]].all()
    assert not cold.outlier_mask[views[2].name][[0, 7, 30]].any()
    # 3 corners fewer move the optimum by ~0.1 px, far inside its ~1 px uncertainty
    np.testing.assert_allclose(warm.intrinsics[:4], cold.intrinsics[:4], atol=0.3)

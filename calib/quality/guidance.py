"""Next-view guidance: which board view would reduce the MPE most.

For each candidate view (board centred on one of 3 x 3 image regions at the
working distance, facing the camera or tilted +-35 deg about the camera's x
or y axis) the corners are projected with the current model, and the
information that view adds to the intrinsics (its own pose eliminated, Schur
complement) is folded into the solve's covariance by a low-rank update:

    Sigma' = Sigma - Sigma E dI (I + E' Sigma E dI)^-1 E' Sigma

(E selects the intrinsics in the state). The MPE of the updated prediction
surface ranks the candidates. Before/after use the same inverse-information
covariance so the comparison is like for like.
"""
from __future__ import annotations

from typing import Any

import mrcal
import numpy as np

from calib.boards import BoardSpec
from calib.quality.prediction import grid_gradients, mpe, student_beta, surface_from_gradients
from calib.quality.uncertainty import UncertaintyContext

REGION_NAMES = [["top-left", "top", "top-right"], ["left", "centre", "right"],
                ["bottom-left", "bottom", "bottom-right"]]
TILTS_DEG = [(0.0, 0.0), (35.0, 0.0), (-35.0, 0.0), (0.0, 35.0), (0.0, -35.0)]


def _view_information(ctx: UncertaintyContext, board: BoardSpec, rt_cam_board: np.ndarray) -> np.ndarray | None:
    """(ni, ni) intrinsics information (unit noise) of one board view, its pose
    eliminated; None when fewer than 4 corners land in the image."""
    pb = board.object_points()
    p, dp_drt, _ = mrcal.transform_point_rt(rt_cam_board, pb, get_gradients=True)
    q, dq_dp, dq_di = mrcal.project(p, ctx.lensmodel, ctx.intrinsics, get_gradients=True)
    w, h = ctx.imagersize
    ok = (p[:, 2] > 0) & (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)
    if ok.sum() < 4:
        return None
    ji = dq_di[ok][..., ctx.intr_cols].reshape(-1, ctx.n_intr_state)
    jf = (dq_dp[ok] @ dp_drt[ok]).reshape(-1, 6)
    iff = jf.T @ jf
    ifi = jf.T @ ji
    try:
        info = ji.T @ ji - ifi.T @ np.linalg.solve(iff, ifi)
    except np.linalg.LinAlgError:  # the view's pose is not constrained by its corners
        return None
    return info if np.all(np.isfinite(info)) else None


def candidate_pose(ctx: UncertaintyContext, board: BoardSpec, q_centre: np.ndarray, distance_m: float,
                   tilt_x_deg: float, tilt_y_deg: float) -> np.ndarray:
    """(6,) rt_cam_board placing the board centre on pixel q_centre at distance_m,
    facing the camera, tilted about the camera x then y axis."""
    v = mrcal.unproject(np.asarray(q_centre, float), ctx.lensmodel, ctx.intrinsics, normalize=True)
    centre = v * distance_m
    r = mrcal.r_from_R(mrcal.R_from_r(np.array([0.0, np.radians(tilt_y_deg), 0.0]))
                       @ mrcal.R_from_r(np.array([np.radians(tilt_x_deg), 0.0, 0.0])))
    local = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0])
    t = centre - mrcal.rotate_point_r(r, local)
    return np.r_[r, t]


def next_view(ctx: UncertaintyContext, board: BoardSpec, s2_px2: float, nu: int, distance_m: float,
              alpha: float = 0.05, roi_mask: np.ndarray | None = None) -> tuple[dict, list[dict]]:
    """Best candidate view and all candidates ranked (predicted MPE, px, over
    roi_mask: (25, 25) bool over the MPE grid, None = everywhere). Every
    number in the result is finite (points where the model does not
    project are left out of the maxima)."""
    if ctx.istate_intrinsics is None or ctx.n_intr_state == 0:
        return {"available": False, "reason": "intrinsics not optimized"}, []
    # y's first block is the intrinsics state, so P Sigma E and E' Sigma E are
    # sub-blocks of the reduced covariance
    ni = ctx.n_intr_state
    r0 = ctx.cov_info_r
    pse = r0[:, :ni]
    ese = r0[:ni, :ni]
    yg = grid_gradients(ctx, distance_m)
    beta = student_beta(alpha, nu)
    base = mpe(surface_from_gradients(yg, r0, s2_px2, beta), roi_mask)
    w, h = ctx.imagersize
    cands: list[dict[str, Any]] = []
    for iy, fy in enumerate((1 / 6, 1 / 2, 5 / 6)):
        for ix, fx in enumerate((1 / 6, 1 / 2, 5 / 6)):
            qc = np.array([fx * (w - 1), fy * (h - 1)])
            for tx, ty in TILTS_DEG:
                rt = candidate_pose(ctx, board, qc, distance_m, tx, ty)
                di = _view_information(ctx, board, rt)
                if di is None:
                    continue
                try:
                    r_new = r0 - pse @ di @ np.linalg.solve(np.eye(ni) + ese @ di, pse.T)
                except np.linalg.LinAlgError:  # a degenerate solve: this candidate cannot be ranked
                    continue
                m = mpe(surface_from_gradients(yg, r_new, s2_px2, beta), roi_mask)
                if m is None:
                    continue
                cands.append({"region": REGION_NAMES[iy][ix], "cell": [ix, iy],
                              "center_px": [float(qc[0]), float(qc[1])],
                              "tilt_deg": {"about_x": tx, "about_y": ty},
                              "distance_m": float(distance_m), "predicted_mpe_px": m})
    cands.sort(key=lambda c: c["predicted_mpe_px"])
    if not cands:
        return {"available": False, "reason": "no candidate view fits in the image"}, []
    best = dict(cands[0])
    if base is None:
        return {"available": False, "reason": "the current MPE is not finite anywhere in the region of interest"}, []
    best.update(available=True, current_mpe_px=base, mpe_reduction_px=base - best["predicted_mpe_px"],
                rt_cam_board=[float(v) for v in candidate_pose(ctx, board, np.array(best["center_px"]), distance_m,
                                                              best["tilt_deg"]["about_x"], best["tilt_deg"]["about_y"])])
    return best, cands

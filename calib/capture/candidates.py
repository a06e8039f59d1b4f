"""A denser set of next-view candidates than calib.quality.guidance's 3 x 3
x 5, for a live session that keeps asking: board centres on a 5 x 5 grid,
9 tilts (guidance's 5 and the four diagonal ones), two distances. Views the
operator cannot show (board not whole in the image) or that the session
would refuse (too close to a held view) are dropped first; the rest are
ranked with guidance's own what-if update of the covariance (the view's
intrinsics information, its pose eliminated) on a coarser MPE grid."""
from __future__ import annotations

from typing import Any

import mrcal
import numpy as np

from calib.boards import BoardSpec
from calib.capture.frame_checks import pose_changes
from calib.capture.next_pose import MARGIN, new_cells_many
from calib.quality.guidance import REGION_NAMES, TILTS_DEG
from calib.quality.prediction import grid_gradients, student_beta, surface_from_gradients
from calib.quality.uncertainty import UncertaintyContext, image_grid
from calib.roi import roi_mask

FRACTIONS = (0.12, 0.31, 0.5, 0.69, 0.88)
TILTS = [*TILTS_DEG, (25.0, 25.0), (25.0, -25.0), (-25.0, 25.0), (-25.0, -25.0)]
DISTANCE_FACTORS = (1.0, 0.8)
MAX_RANKED = 40  # what-if updates per frame (each ~1 ms)
GRID_N = 13


def best_candidate(ctx: UncertaintyContext, board: BoardSpec, s2_px2: float, nu: int, distance_m: float,
                   alpha: float, held: list[np.ndarray], min_pose_change: float, counts: np.ndarray,
                   need_coverage: bool, roi: Any = None) -> dict[str, Any] | None:
    """The view to show next (as guidance's candidate dicts, plus
    rt_cam_board), or None when no candidate is feasible.

    held: the held views' corners (N, 2) px; counts: (ny, nx) coverage
    counts; need_coverage: rank by new coverage cells first (ties: MPE);
    roi: the config's region of interest (calib.roi; None = the whole
    image): the MPE ranked is its maximum over the ROI, as the verdict's."""
    if ctx.istate_intrinsics is None or ctx.n_intr_state == 0:
        return None
    w, h = ctx.imagersize
    # every candidate pose at once: centres x distances x tilts
    specs = [(fx, fy, k, tx, ty) for fy in FRACTIONS for fx in FRACTIONS for k in DISTANCE_FACTORS
             for tx, ty in TILTS]
    qc = np.array([[fx * (w - 1), fy * (h - 1)] for fx, fy, *_ in specs])
    v = mrcal.unproject(qc, ctx.lensmodel, ctx.intrinsics, normalize=True)  # (C, 3)
    dist = np.array([k * distance_m for _, _, k, _, _ in specs])
    R = {t: mrcal.R_from_r(np.array([0.0, np.radians(t[1]), 0.0])) @ mrcal.R_from_r(np.array([np.radians(t[0]), 0, 0]))
         for t in TILTS}
    Rs = np.array([R[(tx, ty)] for *_, tx, ty in specs])  # (C, 3, 3)
    local = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0])
    t = v * dist[:, None] - Rs @ local
    pb = board.object_points()
    p_cam = np.einsum("cij,nj->cni", Rs, pb) + t[:, None, :]  # (C, N, 3)
    q = mrcal.project(p_cam, ctx.lensmodel, ctx.intrinsics)  # (C, N, 2)
    mx, my = MARGIN * w, MARGIN * h
    ok = (np.all(np.isfinite(q), axis=(1, 2)) & np.all(p_cam[..., 2] > 0, axis=1)
          & np.all((q[..., 0] >= mx) & (q[..., 0] <= w - mx) & (q[..., 1] >= my) & (q[..., 1] <= h - my), axis=1))
    if held and ok.any():
        # on 9 corners spread over the board: the same mean displacement to
        # within a few %, at 1/8 of the cost
        sub = np.unique(np.linspace(0, q.shape[1] - 1, 9).round().astype(int))
        idx = np.flatnonzero(ok)
        ok[idx] = pose_changes(q[idx][:, sub], np.array(held)[:, sub], (w, h)) >= min_pose_change
    feasible = []
    idx = np.flatnonzero(ok)
    n_new = -new_cells_many(q[idx], counts, (w, h)) if need_coverage else np.zeros(len(idx), int)
    rt_all = np.concatenate([mrcal.r_from_R(Rs[idx]), t[idx]], axis=1) if len(idx) else np.zeros((0, 6))
    for j, i in enumerate(idx):
        fx, fy, k, tx, ty = specs[i]
        feasible.append((int(n_new[j]), fx, fy, k, tx, ty, qc[i], rt_all[j]))
    if not feasible:
        return None
    # the most new cells first; a deterministic spread over the rest
    feasible.sort(key=lambda c: c[0])
    if len(feasible) > MAX_RANKED:
        idx = np.unique(np.linspace(0, len(feasible) - 1, MAX_RANKED).round().astype(int))
        top = [c for c in feasible if c[0] == feasible[0][0]][:MAX_RANKED // 2]
        feasible = top + [feasible[i] for i in idx if feasible[i] not in top][:MAX_RANKED - len(top)]
    ni = ctx.n_intr_state
    r0 = ctx.cov_info_r
    pse, ese = r0[:, :ni], r0[:ni, :ni]
    yg = grid_gradients(ctx, distance_m, GRID_N)
    inside = roi_mask(roi, (w, h), image_grid((w, h), GRID_N, GRID_N))
    if not inside.any():
        return None
    yg = yg[inside]
    beta = student_beta(alpha, nu)
    base = float(np.nanmax(surface_from_gradients(yg, r0, s2_px2, beta)))
    rts = np.array([c[7] for c in feasible])
    maxima = _predicted_maxima(ctx, board, rts, r0, pse, ese, yg, s2_px2, beta)
    best, best_key = None, None
    for (cells, fx, fy, k, tx, ty, qc, rt), m in zip(feasible, maxima, strict=True):
        if not np.isfinite(m):
            continue
        key = (cells, float(m))
        if best_key is None or key < best_key:
            ix, iy = min(int(fx * 3), 2), min(int(fy * 3), 2)
            best_key = key
            best = {"region": REGION_NAMES[iy][ix], "cell": [ix, iy], "center_px": [float(qc[0]), float(qc[1])],
                    "tilt_deg": {"about_x": tx, "about_y": ty}, "distance_m": float(k * distance_m),
                    "predicted_mpe_px": float(m), "current_mpe_px": base, "rt_cam_board": [float(x) for x in rt]}
    return best


def _predicted_maxima(ctx: UncertaintyContext, board: BoardSpec, rts: np.ndarray, r0: np.ndarray, pse: np.ndarray,
                      ese: np.ndarray, yg: np.ndarray, s2_px2: float, beta: float) -> np.ndarray:
    """(K,) the maximum predicted error (px) over the grid gradients yg
    (G, 2, Ny) after adding each candidate view rts (K, 6): guidance's
    what-if update (the view's intrinsics information, its pose eliminated,
    calib.quality.guidance._view_information) for all candidates at once;
    NaN for a candidate whose update is not defined (fewer than 4 corners
    in the image, a singular system, nothing finite)."""
    k = len(rts)
    ni = ctx.n_intr_state
    out = np.full(k, np.nan)
    if k == 0:
        return out
    p, dp_drt, _ = mrcal.transform_point_rt(rts[:, None, :], board.object_points(), get_gradients=True)
    q, dq_dp, dq_di = mrcal.project(p, ctx.lensmodel, ctx.intrinsics, get_gradients=True)
    w, h = ctx.imagersize
    ok = (p[..., 2] > 0) & (q[..., 0] >= 0) & (q[..., 0] <= w - 1) & (q[..., 1] >= 0) & (q[..., 1] <= h - 1)
    wgt = ok[..., None, None].astype(float)  # corners outside the image add nothing
    ji = (dq_di[..., ctx.intr_cols] * wgt).reshape(k, -1, ni)
    jf = ((dq_dp @ dp_drt) * wgt).reshape(k, -1, 6)
    jft = np.swapaxes(jf, 1, 2)
    iff, ifi = jft @ jf, jft @ ji
    eye = np.eye(ni)
    for i in range(k):  # a singular system is one candidate's problem: solved one by one
        if ok[i].sum() < 4:
            continue
        try:
            info = ji[i].T @ ji[i] - ifi[i].T @ np.linalg.solve(iff[i], ifi[i])
            if not np.all(np.isfinite(info)):
                continue
            r_new = r0 - pse @ info @ np.linalg.solve(eye + ese @ info, pse.T)
        except np.linalg.LinAlgError:
            continue
        surf = surface_from_gradients(yg, r_new, s2_px2, beta)
        if np.isfinite(surf).any():
            out[i] = float(np.nanmax(surf))
    return out

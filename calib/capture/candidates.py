"""A denser set of next-view candidates than calib.quality.guidance's 3 x 3
x 5, for a live session that keeps asking: board centres on a 5 x 5 grid,
9 tilts (guidance's 5 and the four diagonal ones), two distances. Views the
operator cannot show (board not whole in the image) or that the session
would refuse (too close to a held view) are dropped first; the rest are
ranked with guidance's own what-if update of the covariance (the view's
intrinsics information, its pose eliminated) on a coarser MPE grid."""
from __future__ import annotations

from typing import Any

import numpy as np

from calib.boards import BoardSpec
from calib.capture.frame_checks import pose_change
from calib.capture.next_pose import board_pixels, fits, new_cells, pose_through
from calib.quality.guidance import REGION_NAMES, TILTS_DEG, _view_information
from calib.quality.prediction import grid_gradients, student_beta, surface_from_gradients
from calib.quality.uncertainty import UncertaintyContext

FRACTIONS = (0.12, 0.31, 0.5, 0.69, 0.88)
TILTS = [*TILTS_DEG, (25.0, 25.0), (25.0, -25.0), (-25.0, 25.0), (-25.0, -25.0)]
DISTANCE_FACTORS = (1.0, 0.8)
MAX_RANKED = 60  # what-if updates per frame (each ~1 ms)
GRID_N = 13


def best_candidate(ctx: UncertaintyContext, board: BoardSpec, s2_px2: float, nu: int, distance_m: float,
                   alpha: float, held: list[np.ndarray], min_pose_change: float, counts: np.ndarray,
                   need_coverage: bool) -> dict[str, Any] | None:
    """The view to show next (as guidance's candidate dicts, plus
    rt_cam_board), or None when no candidate is feasible.

    held: the held views' corners (N, 2) px; counts: (ny, nx) coverage
    counts; need_coverage: rank by new coverage cells first (ties: MPE)."""
    if ctx.istate_intrinsics is None or ctx.n_intr_state == 0:
        return None
    w, h = ctx.imagersize
    feasible = []
    for fy in FRACTIONS:
        for fx in FRACTIONS:
            qc = np.array([fx * (w - 1), fy * (h - 1)])
            for k in DISTANCE_FACTORS:
                for tx, ty in TILTS:
                    rt = pose_through(ctx.lensmodel, ctx.intrinsics, board, qc, k * distance_m, tx, ty)
                    q = board_pixels(rt, ctx.lensmodel, ctx.intrinsics, board)
                    if not fits(q, (w, h)) or (held and pose_change(q, held, (w, h)) < min_pose_change):
                        continue
                    feasible.append((-new_cells(q, counts, (w, h)) if need_coverage else 0, fx, fy, k, tx, ty, qc, rt))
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
    beta = student_beta(alpha, nu)
    base = float(np.nanmax(surface_from_gradients(yg, r0, s2_px2, beta)))
    best, best_key = None, None
    for cells, fx, fy, k, tx, ty, qc, rt in feasible:
        di = _view_information(ctx, board, rt)
        if di is None:
            continue
        try:
            r_new = r0 - pse @ di @ np.linalg.solve(np.eye(ni) + ese @ di, pse.T)
        except np.linalg.LinAlgError:
            continue
        m = float(np.nanmax(surface_from_gradients(yg, r_new, s2_px2, beta)))
        if not np.isfinite(m):
            continue
        key = (cells, m)
        if best_key is None or key < best_key:
            ix, iy = min(int(fx * 3), 2), min(int(fy * 3), 2)
            best_key = key
            best = {"region": REGION_NAMES[iy][ix], "cell": [ix, iy], "center_px": [float(qc[0]), float(qc[1])],
                    "tilt_deg": {"about_x": tx, "about_y": ty}, "distance_m": float(k * distance_m),
                    "predicted_mpe_px": m, "current_mpe_px": base, "rt_cam_board": [float(x) for x in rt]}
    return best

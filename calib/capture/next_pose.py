"""The next pose to show, as words and as the board's outline on the imager.

With a solution the pose is one of calib.quality.guidance's candidates (3 x 3
image regions x 5 tilts at the working distance, ranked by the MPE they would
leave): only candidates whose whole board lands inside the image (a margin
for the operator's hand) can be shown -- a chessboard is detected whole or
not at all; while the coverage gate fails, the candidate adding the most
uncovered coverage cells wins (ties: the lower predicted MPE), else the
lowest predicted MPE. Before the first solve (fewer than 3 views) it comes
from coverage: the 3 x 3 image region holding the fewest corners, with a tilt
taken in turn from guidance's tilt list, drawn through a provisional pinhole
camera.
"""
from __future__ import annotations

from typing import Any

import mrcal
import numpy as np

from calib.boards import BoardSpec
from calib.capture.frame_checks import pose_change
from calib.quality.guidance import REGION_NAMES, TILTS_DEG

# before a solve: the board is proposed this far away that it fills about
# this fraction of the image width
_FILL = 0.3
# a proposed board keeps this fraction of the image size from the edges
MARGIN = 0.03


def pose_through(lensmodel: str, intrinsics: np.ndarray, board: BoardSpec, q_centre: np.ndarray,
                 distance_m: float, tilt_x_deg: float, tilt_y_deg: float) -> np.ndarray:
    """(6,) rt_cam_board: board centre on pixel q_centre at distance_m,
    tilted about the camera x then y axis (as guidance.candidate_pose)."""
    v = mrcal.unproject(np.asarray(q_centre, float), lensmodel, np.asarray(intrinsics, float), normalize=True)
    r = mrcal.r_from_R(mrcal.R_from_r(np.array([0.0, np.radians(tilt_y_deg), 0.0]))
                       @ mrcal.R_from_r(np.array([np.radians(tilt_x_deg), 0.0, 0.0])))
    local = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0])
    return np.r_[r, v * distance_m - mrcal.rotate_point_r(r, local)]


def board_pixels(rt: np.ndarray, lensmodel: str, intrinsics: np.ndarray, board: BoardSpec) -> np.ndarray:
    """(N, 2) px: every corner of the board at pose rt."""
    return mrcal.project(mrcal.transform_point_rt(rt, board.object_points()), lensmodel,
                         np.asarray(intrinsics, float))


def fits(q: np.ndarray, imagersize: tuple[int, int], margin: float = MARGIN) -> bool:
    """Every pixel of q (N, 2) inside the image, ``margin`` of its size from the edges."""
    w, h = imagersize
    return bool(np.all(np.isfinite(q)) and np.all(q[:, 0] >= margin * w) and np.all(q[:, 0] <= (1 - margin) * w)
                and np.all(q[:, 1] >= margin * h) and np.all(q[:, 1] <= (1 - margin) * h))


def new_cells(q: np.ndarray, counts: np.ndarray, imagersize: tuple[int, int]) -> int:
    """How many empty cells of a coverage grid ``counts`` (ny, nx) the pixels q would fill."""
    ny, nx = counts.shape
    w, h = imagersize
    ix = np.clip(((q[:, 0] + 0.5) / w * nx).astype(int), 0, nx - 1)
    iy = np.clip(((q[:, 1] + 0.5) / h * ny).astype(int), 0, ny - 1)
    return len({(a, b) for a, b in zip(iy, ix, strict=True) if counts[a, b] == 0})


def new_cells_many(q: np.ndarray, counts: np.ndarray, imagersize: tuple[int, int]) -> np.ndarray:
    """:func:`new_cells` of many corner sets q (C, N, 2) at once: (C,) ints."""
    ny, nx = counts.shape
    w, h = imagersize
    ix = np.clip(((q[..., 0] + 0.5) / w * nx).astype(int), 0, nx - 1)
    iy = np.clip(((q[..., 1] + 0.5) / h * ny).astype(int), 0, ny - 1)
    flat = iy * nx + ix  # (C, N)
    empty = counts.ravel()[flat] == 0
    hit = np.zeros((q.shape[0], ny * nx), bool)
    rows = np.broadcast_to(np.arange(q.shape[0])[:, None], flat.shape)
    hit[rows[empty], flat[empty]] = True
    return hit.sum(axis=1)


def choose(candidates: list[dict[str, Any]], lensmodel: str, intrinsics: np.ndarray, board: BoardSpec,
           imagersize: tuple[int, int], counts: np.ndarray, need_coverage: bool,
           held: list[np.ndarray] | None = None, min_pose_change: float = 0.0) -> dict[str, Any] | None:
    """The candidate to show (module docstring), with its rt_cam_board; None
    when no candidate fits in the image. Candidates whose corners would lie
    within ``min_pose_change`` (calib.capture.frame_checks.pose_change) of a
    ``held`` view's are skipped: the session would refuse them."""
    best, best_key = None, None
    for c in candidates:
        t = c["tilt_deg"]
        rt = pose_through(lensmodel, intrinsics, board, np.array(c["center_px"]), c["distance_m"],
                          t["about_x"], t["about_y"])
        q = board_pixels(rt, lensmodel, intrinsics, board)
        if not fits(q, imagersize):
            continue
        if held and pose_change(q, held, imagersize) < min_pose_change:
            continue
        key = (-new_cells(q, counts, imagersize) if need_coverage else 0, c["predicted_mpe_px"])
        if best_key is None or key < best_key:
            best, best_key = {**c, "rt_cam_board": [float(x) for x in rt]}, key
    return best


def board_outline(rt_cam_board: np.ndarray, lensmodel: str, intrinsics: np.ndarray,
                  board: BoardSpec) -> list[list[float]]:
    """(4, 2) px: the board's outer corners (first, last of row 0, last, first
    of the last row) projected into the image."""
    pb = board.object_points().reshape(board.rows, board.cols, 3)
    quad = np.array([pb[0, 0], pb[0, -1], pb[-1, -1], pb[-1, 0]])
    q = mrcal.project(mrcal.transform_point_rt(np.asarray(rt_cam_board, float), quad), lensmodel,
                      np.asarray(intrinsics, float))
    return [[float(x), float(y)] for x, y in q]


def pose_words(region: str, tilt_x_deg: float, tilt_y_deg: float, distance_m: float) -> str:
    """"hold the board at the top-left, tilted 35 deg about x (top edge away), at 0.80 m"."""
    if tilt_x_deg == 0 and tilt_y_deg == 0:
        tilt = "facing the camera"
    elif tilt_x_deg != 0:
        edge = "top edge away" if tilt_x_deg > 0 else "bottom edge away"
        tilt = f"tilted {abs(tilt_x_deg):.0f} deg about x ({edge})"
    else:
        edge = "right edge away" if tilt_y_deg > 0 else "left edge away"
        tilt = f"tilted {abs(tilt_y_deg):.0f} deg about y ({edge})"
    where = "in the centre" if region == "centre" else f"at the {region}"
    return f"hold the board {where}, {tilt}, at {distance_m:.2f} m"


def pose_doc(region: str, cell: list[int], center_px: list[float], tilt_x: float, tilt_y: float,
             distance_m: float, outline: list[list[float]], source: str, **extra: Any) -> dict[str, Any]:
    return {"region": region, "cell": cell, "center_px": center_px,
            "tilt_deg": {"about_x": tilt_x, "about_y": tilt_y}, "distance_m": float(distance_m),
            "words": pose_words(region, tilt_x, tilt_y, distance_m), "outline_px": outline,
            "source": source, **extra}


def from_guidance(best: dict[str, Any], lensmodel: str, intrinsics: np.ndarray, board: BoardSpec) -> dict[str, Any]:
    """next_pose from guidance.next_view's best candidate (which has rt_cam_board)."""
    t = best["tilt_deg"]
    return pose_doc(best["region"], best["cell"], best["center_px"], t["about_x"], t["about_y"],
                    best["distance_m"], board_outline(np.array(best["rt_cam_board"]), lensmodel, intrinsics, board),
                    "guidance", rt_cam_board=[float(x) for x in best["rt_cam_board"]],
                    predicted_mpe_px=best.get("predicted_mpe_px"),
                    current_mpe_px=best.get("current_mpe_px"))


def region_counts(corners: np.ndarray, imagersize: tuple[int, int]) -> np.ndarray:
    """(3, 3) corners per third of the image (row = y); corners (M, 2) px."""
    w, h = imagersize
    c = corners[np.all(np.isfinite(corners), axis=1)]
    ix = np.clip((c[:, 0] / w * 3).astype(int), 0, 2)
    iy = np.clip((c[:, 1] / h * 3).astype(int), 0, 2)
    counts = np.zeros((3, 3), int)
    np.add.at(counts, (iy, ix), 1)
    return counts


def from_coverage(corners: np.ndarray, n_views: int, imagersize: tuple[int, int], board: BoardSpec,
                  focal_px: float, apparent_width_px: float | None = None) -> dict[str, Any]:
    """next_pose before any solve: the emptiest third of the image (ties: the
    centre first, then reading order) where the board fits, tilt
    TILTS_DEG[n_views % 5] (else facing the camera), through a pinhole
    camera of focal ``focal_px`` centred on the image, at the distance where
    the board's first row spans ``apparent_width_px`` (the views held so
    far; default _FILL of the width). The outline hardly depends on the
    focal length guessed (only the tilts' perspective does); the distance
    said is only as good as that guess."""
    w, h = imagersize
    counts = region_counts(corners, imagersize)
    order = [(1, 1)] + [(iy, ix) for iy in range(3) for ix in range(3) if (iy, ix) != (1, 1)]
    order.sort(key=lambda c: counts[c])  # stable: ties keep the centre-first order
    board_w = (board.cols - 1) * board.square_m
    d = focal_px * board_w / (apparent_width_px or _FILL * w)
    intr = np.array([focal_px, focal_px, (w - 1) / 2, (h - 1) / 2])
    tilts = [TILTS_DEG[n_views % len(TILTS_DEG)], (0.0, 0.0)]
    chosen = None
    for tx, ty in tilts:
        for iy, ix in order:
            qc = np.array([(2 * ix + 1) / 6 * (w - 1), (2 * iy + 1) / 6 * (h - 1)])
            rt = pose_through("LENSMODEL_PINHOLE", intr, board, qc, d, tx, ty)
            if fits(board_pixels(rt, "LENSMODEL_PINHOLE", intr, board), imagersize):
                chosen = (iy, ix, tx, ty, qc, rt)
                break
        if chosen is not None:
            break
    if chosen is None:  # the board does not fit anywhere at this distance: the centre, facing
        qc = np.array([(w - 1) / 2, (h - 1) / 2])
        chosen = (1, 1, 0.0, 0.0, qc, pose_through("LENSMODEL_PINHOLE", intr, board, qc, d, 0.0, 0.0))
    iy, ix, tx, ty, qc, rt = chosen
    return pose_doc(REGION_NAMES[iy][ix], [ix, iy], [float(qc[0]), float(qc[1])], tx, ty, d,
                    board_outline(rt, "LENSMODEL_PINHOLE", intr, board), "coverage",
                    rt_cam_board=[float(x) for x in rt])

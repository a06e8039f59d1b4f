"""The next pose to show, as words and as the board's outline on the imager.

With a solution the pose is calib.quality.guidance's best candidate (the view
that lowers the MPE most). Before the first solve (fewer than 3 views) it
comes from coverage: the 3 x 3 image region holding the fewest corners, with
a tilt taken in turn from guidance's tilt list, drawn through a provisional
pinhole camera.
"""
from __future__ import annotations

from typing import Any

import mrcal
import numpy as np

from calib.boards import BoardSpec
from calib.quality.guidance import REGION_NAMES, TILTS_DEG

# a board this far away fills about this fraction of the image width
_FILL = 0.45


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
                    "guidance", predicted_mpe_px=best.get("predicted_mpe_px"),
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
                  focal_px: float, distance_m: float | None) -> dict[str, Any]:
    """next_pose before any solve: the emptiest third of the image (ties: the
    centre first, then reading order), tilt TILTS_DEG[n_views % 5], through a
    pinhole camera of focal ``focal_px`` centred on the image."""
    w, h = imagersize
    counts = region_counts(corners, imagersize)
    order = [(1, 1)] + [(iy, ix) for iy in range(3) for ix in range(3) if (iy, ix) != (1, 1)]
    iy, ix = min(order, key=lambda c: counts[c])
    tx, ty = TILTS_DEG[n_views % len(TILTS_DEG)]
    board_w = (board.cols - 1) * board.square_m
    d = distance_m if distance_m else focal_px * board_w / (_FILL * w)
    intr = np.array([focal_px, focal_px, (w - 1) / 2, (h - 1) / 2])
    qc = np.array([(2 * ix + 1) / 6 * (w - 1), (2 * iy + 1) / 6 * (h - 1)])
    v = mrcal.unproject(qc, "LENSMODEL_PINHOLE", intr, normalize=True)
    r = mrcal.r_from_R(mrcal.R_from_r(np.array([0.0, np.radians(ty), 0.0]))
                       @ mrcal.R_from_r(np.array([np.radians(tx), 0.0, 0.0])))
    local = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0])
    rt = np.r_[r, v * d - mrcal.rotate_point_r(r, local)]
    return pose_doc(REGION_NAMES[iy][ix], [ix, iy], [float(qc[0]), float(qc[1])], tx, ty, d,
                    board_outline(rt, "LENSMODEL_PINHOLE", intr, board), "coverage")

"""Per-frame checks of a live capture session, before a frame is solved:
is the board sharp, is enough of it seen, is its pose new.

All pixel quantities are in the frame's own pixels; corners are (N, 2) in
the board's canonical order with NaN rows for corners not seen.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calib.boards import BoardSpec


@dataclass(frozen=True)
class FrameLimits:
    """Thresholds of the frame checks.

    max_blur_px: largest accepted edge blur (the sigma, px, of a Gaussian
        that would turn a step edge into the board's observed edges).
    min_corner_fraction: smallest accepted fraction of the board's corners seen.
    min_pose_change: smallest accepted mean corner displacement against every
        view already held, as a fraction of the image diagonal.
    """

    max_blur_px: float = 3.0
    min_corner_fraction: float = 0.5
    min_pose_change: float = 0.03


def edge_blur_px(gray: np.ndarray, corners: np.ndarray) -> float:
    """Edge blur (px) inside the board's bounding box: for a step edge of
    contrast C blurred by a Gaussian of sigma s the steepest gradient is
    C / (sqrt(2 pi) s), so s = C / (sqrt(2 pi) g_max). C is the 2..98 %
    intensity spread and g_max the 99.5 % gradient magnitude in the box.

    gray: uint8 (H, W); corners: (N, 2) px (NaN rows ignored)."""
    c = corners[np.isfinite(corners[:, 0])]
    h, w = gray.shape[:2]
    x0, y0 = np.floor(c.min(axis=0)).astype(int)
    x1, y1 = np.ceil(c.max(axis=0)).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1 + 1, w), min(y1 + 1, h)
    roi = gray[y0:y1, x0:x1].astype(np.float32)
    if roi.shape[0] < 4 or roi.shape[1] < 4:
        return float("inf")
    gx = cv2.Sobel(roi, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(roi, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    # the 3x3 Sobel smooths a sharp step over ~2 px: a perfect edge reads as
    # blur ~0.8 px, which is the floor of this measure
    g = float(np.percentile(np.hypot(gx, gy), 99.5))
    lo, hi = np.percentile(roi, [2, 98])
    contrast = float(hi - lo)
    if g <= 0 or contrast <= 0:
        return float("inf")
    return contrast / (np.sqrt(2 * np.pi) * g)


def seen_fraction(corners: np.ndarray, board: BoardSpec) -> float:
    """Fraction of the board's corners seen (finite rows)."""
    return float(np.isfinite(corners[:, 0]).sum()) / float(board.n_corners)


def pose_change(corners: np.ndarray, held: list[np.ndarray], imagersize: tuple[int, int]) -> float:
    """Smallest mean displacement of the corners against any held view's,
    over the corners both saw, as a fraction of the image diagonal
    (inf when nothing is held)."""
    diag = float(np.hypot(*imagersize))
    best = float("inf")
    for other in held:
        both = np.isfinite(corners[:, 0]) & np.isfinite(other[:, 0])
        if both.sum() < 4:
            continue
        d = float(np.mean(np.linalg.norm(corners[both] - other[both], axis=1))) / diag
        best = min(best, d)
    return best


def pose_changes(candidates: np.ndarray, held: np.ndarray, imagersize: tuple[int, int]) -> np.ndarray:
    """:func:`pose_change` of many candidate corner sets at once: (C,)
    from candidates (C, N, 2) and held views (H, N, 2) (inf when H = 0 or
    no held view shares 4 corners with a candidate)."""
    if len(held) == 0:
        return np.full(len(candidates), np.inf)
    diag = float(np.hypot(*imagersize))
    both = np.isfinite(candidates[:, None, :, 0]) & np.isfinite(held[None, :, :, 0])  # (C, H, N)
    d = np.linalg.norm(np.nan_to_num(candidates[:, None]) - np.nan_to_num(held[None]), axis=-1)  # (C, H, N)
    n = both.sum(axis=-1)
    mean = np.where(n >= 4, (d * both).sum(axis=-1) / np.maximum(n, 1), np.inf) / diag
    return mean.min(axis=1)

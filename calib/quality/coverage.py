"""Where in the image the calibration saw corners.

coverage = fraction of the cells of an nx x ny grid over the imager holding at
least one inlier corner, counting only the cells whose centre lies in the
region of interest (calib.roi); also the convex-hull area fraction of all
corners (whole image).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from calib.roi import roi_mask


@dataclass
class Coverage:
    """counts: (ny, nx) inlier corners per cell; fraction: cells with >= 1
    corner / cells in the ROI (None when no cell centre lies in the ROI);
    hull_fraction: convex-hull area / image area; hull: (K, 2) hull vertices
    px; corners: (M, 2) the corners px; in_roi: (ny, nx) the cells counted;
    fraction_full_image: the same fraction over all cells."""

    counts: np.ndarray
    fraction: float | None
    hull_fraction: float
    hull: np.ndarray
    corners: np.ndarray
    in_roi: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    fraction_full_image: float = 0.0


def coverage_from_corners(corners: np.ndarray, imagersize: tuple[int, int], nx: int = 10, ny: int = 10,
                          roi: Any = None) -> Coverage:
    """corners: (M, 2) observed pixels (NaN rows ignored); roi: calib.roi
    ROI (None: the whole image)."""
    w, h = imagersize
    c = np.asarray(corners, float).reshape(-1, 2)
    c = c[np.all(np.isfinite(c), axis=1)]
    c = c[(c[:, 0] >= -0.5) & (c[:, 0] < w - 0.5) & (c[:, 1] >= -0.5) & (c[:, 1] < h - 0.5)]
    ix = np.clip(((c[:, 0] + 0.5) / w * nx).astype(int), 0, nx - 1)
    iy = np.clip(((c[:, 1] + 0.5) / h * ny).astype(int), 0, ny - 1)
    counts = np.zeros((ny, nx), int)
    np.add.at(counts, (iy, ix), 1)
    if len(c) >= 3:
        hull = cv2.convexHull(c.astype(np.float32)).reshape(-1, 2).astype(float)
        hull_area = float(cv2.contourArea(hull.astype(np.float32)))
    else:
        hull, hull_area = c.copy(), 0.0
    centres = np.stack(np.meshgrid((np.arange(nx) + 0.5) * w / nx - 0.5, (np.arange(ny) + 0.5) * h / ny - 0.5),
                       axis=-1)
    in_roi = roi_mask(roi, imagersize, centres)
    frac = float(np.mean(counts[in_roi] > 0)) if in_roi.any() else None
    return Coverage(counts, frac, hull_area / float(w * h), hull, c, in_roi, float(np.mean(counts > 0)))


def solution_corners(observations, solution) -> np.ndarray:
    """(M, 2) inlier corners of the views a solution used (by view name)."""
    parts = []
    for obs in observations:
        if not obs.usable or obs.name not in solution.residuals:
            continue
        keep = obs.seen.copy()
        mask = solution.outlier_mask.get(obs.name)
        if mask is not None:
            keep &= ~np.asarray(mask, bool)
        parts.append(obs.corners[keep])
    return np.concatenate(parts) if parts else np.zeros((0, 2))

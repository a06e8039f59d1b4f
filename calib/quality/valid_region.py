"""mrcal's valid-intrinsics region, computed as ``mrcal-calibrate-cameras``
computes it, and what it means for the region of interest.

mrcal-calibrate-cameras (``--valid-intrinsics-region-parameters``, default
``1 0.5 1.5 3 0``) calls ``mrcal.calibration._compute_valid_intrinsics_region``
with, in units of the observed pixel noise sigma_obs = std of the board
measurements' residuals:

- projection uncertainty (worst direction, at infinity: range 0) < 1 sigma_obs;
- for lean models (not LENSMODEL_SPLINED_*) also, per cell of a 30-wide grid,
  |mean residual| < 0.5 px, residual stdev < 1.5 sigma_obs, > 3 observations.

The region is the largest contour of the cells passing all tests, (N, 2) px
(an empty (0, 2) array: computed, empty). Written into the model
(``model.valid_intrinsics_region(contour)``) it travels with every
.cameramodel file.

Figures for the verdict: ``valid_roi_fraction`` = fraction of the ROI (sampled
on a dense pixel grid) inside the region; a sentence in words ("valid within
the central 40 % of the image; the top-left corner was never observed").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mrcal
import numpy as np

from calib.roi import points_in_polygon, roi_mask

# mrcal-calibrate-cameras' --valid-intrinsics-region-parameters defaults
MRCAL_DEFAULT_PARAMETERS = (1.0, 0.5, 1.5, 3.0, 0.0)
# the dense pixel grid the ROI fraction is sampled on
SAMPLE_NX, SAMPLE_NY = 96, 72
CORNER_NAMES = {(0, 0): "top-left", (1, 0): "top-right", (0, 1): "bottom-left", (1, 1): "bottom-right"}


@dataclass
class ValidRegion:
    """contour_px: (N, 2) px closed contour, (0, 2) when empty, None when it
    could not be computed (``reason`` says why); threshold_px: the
    uncertainty threshold used (px); observed_sigma_px: mrcal's sigma_obs."""

    contour_px: np.ndarray | None
    threshold_px: float | None
    observed_sigma_px: float | None
    reason: str | None = None


def compute_valid_region(model: Any, optimization_inputs: dict | None,
                         parameters: tuple[float, float, float, float, float] = MRCAL_DEFAULT_PARAMETERS
                         ) -> ValidRegion:
    """mrcal-calibrate-cameras' valid-intrinsics region of ``model`` (an
    mrcal.cameramodel carrying optimization_inputs; optimization_inputs: the
    decoded dict, to avoid decoding it again)."""
    oi = optimization_inputs
    if model is None or oi is None:
        return ValidRegion(None, None, None, "needs the solve's optimization inputs (mrcal backend)")
    try:
        x = mrcal.optimizer_callback(**oi, no_jacobian=True)[1]
        sigma_obs = float(np.std(mrcal.measurements_board(oi, x=x).ravel()))
        k_unc, k_mean, k_std, k_count, distance = parameters
        contour = mrcal.calibration._compute_valid_intrinsics_region(
            model, k_unc * sigma_obs, k_mean, k_std * sigma_obs, k_count, distance)
    except Exception as e:  # noqa: BLE001 - mrcal-calibrate-cameras too continues without a region
        return ValidRegion(None, None, None, f"mrcal could not compute it: {type(e).__name__}: {e}")
    c = np.zeros((0, 2)) if contour is None else np.asarray(contour, float).reshape(-1, 2)
    return ValidRegion(c, k_unc * sigma_obs, sigma_obs)


def sample_points(imagersize: tuple[int, int], nx: int = SAMPLE_NX, ny: int = SAMPLE_NY) -> np.ndarray:
    """(ny, nx, 2) px cell centres of an nx x ny grid over the imager."""
    w, h = imagersize
    gx = (np.arange(nx) + 0.5) * w / nx - 0.5
    gy = (np.arange(ny) + 0.5) * h / ny - 0.5
    return np.stack(np.meshgrid(gx, gy), axis=-1)


def inside_region(contour_px: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(...) bool: q (..., 2) px inside the closed contour (empty: none)."""
    c = np.asarray(contour_px, float).reshape(-1, 2)
    if len(c) < 3:
        return np.zeros(q.shape[:-1], bool)
    return points_in_polygon(c, np.asarray(q, float))


def valid_roi_fraction(contour_px: np.ndarray | None, roi: Any, imagersize: tuple[int, int]) -> float | None:
    """Fraction (0..1) of the ROI inside the valid-intrinsics region, None
    when the region is unknown or the ROI holds no sample point."""
    if contour_px is None:
        return None
    q = sample_points(imagersize)
    in_roi = roi_mask(roi, imagersize, q)
    if not in_roi.any():
        return None
    return float(np.mean(inside_region(contour_px, q[in_roi])))


def central_fraction(contour_px: np.ndarray, imagersize: tuple[int, int], steps: int = 100) -> float:
    """The largest r (0..1, fraction of the half-diagonal) such that the disc
    of radius r about the image centre lies inside the region (sampled)."""
    w, h = imagersize
    c = np.array([(w - 1) / 2, (h - 1) / 2])
    half = np.hypot(w, h) / 2
    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    if not inside_region(contour_px, c[None])[0]:
        return 0.0
    best = 0.0
    for k in range(1, steps + 1):
        r = k / steps
        if not inside_region(contour_px, c + r * half * ring).all():
            break
        best = r
    return best


def corner_states(contour_px: np.ndarray | None, corners_px: np.ndarray, imagersize: tuple[int, int],
                  frac: float = 0.15) -> dict[str, str]:
    """Per image corner (a frac x frac box of the image): "never observed"
    (no board corner in it), "outside" (observed, but none of it inside the
    valid region) or "valid"."""
    w, h = imagersize
    obs = np.asarray(corners_px, float).reshape(-1, 2)
    out: dict[str, str] = {}
    for (ix, iy), name in CORNER_NAMES.items():
        x0, x1 = (0.0, frac * w) if ix == 0 else ((1 - frac) * w, float(w))
        y0, y1 = (0.0, frac * h) if iy == 0 else ((1 - frac) * h, float(h))
        seen = bool(np.any((obs[:, 0] >= x0 - 0.5) & (obs[:, 0] < x1 - 0.5)
                           & (obs[:, 1] >= y0 - 0.5) & (obs[:, 1] < y1 - 0.5))) if len(obs) else False
        if not seen:
            out[name] = "never observed"
            continue
        box = np.stack(np.meshgrid(np.linspace(x0, x1 - 1, 6), np.linspace(y0, y1 - 1, 6)), axis=-1)
        ok = contour_px is not None and bool(inside_region(contour_px, box).any())
        out[name] = "valid" if ok else "outside"
    return out


def describe_region(contour_px: np.ndarray | None, corners_px: np.ndarray, imagersize: tuple[int, int],
                    reason: str | None = None) -> str:
    """The valid-intrinsics region in words for a person, e.g. "valid within
    the central 40 % of the image (a disc of 40 % of the half-diagonal; the
    region covers 52 % of the image); the top-left corner was never observed"."""
    if contour_px is None:
        return f"no valid-intrinsics region: {reason or 'not computed'}"
    states = corner_states(contour_px, corners_px, imagersize)
    never = [n for n, s in states.items() if s == "never observed"]
    outside = [n for n, s in states.items() if s == "outside"]
    if len(contour_px) < 3:
        text = ("no part of the image is valid: the projection uncertainty is above mrcal's threshold "
                "(1 x the observed pixel noise, at infinity) everywhere")
    else:
        q = sample_points(imagersize)
        area = float(np.mean(inside_region(contour_px, q)))
        r = central_fraction(contour_px, imagersize)
        if r > 0:
            text = (f"valid within the central {100 * r:.0f} % of the image (a disc of {100 * r:.0f} % of the "
                    f"half-diagonal about the centre; the region covers {100 * area:.0f} % of the image)")
        else:
            text = f"valid in {100 * area:.0f} % of the image, not including its centre"
    if never:
        text += f"; the {_join(never)} corner{'s were' if len(never) > 1 else ' was'} never observed"
    if outside and len(contour_px) >= 3:
        text += f"; the {_join(outside)} corner{'s are' if len(outside) > 1 else ' is'} outside the region"
    return text


def _join(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]

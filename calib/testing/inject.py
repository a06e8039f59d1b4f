"""Deliberately bad views for testing and benchmarking the subset search
(real images made bad the way stations make them bad)."""
from __future__ import annotations

import cv2
import numpy as np

from calib.boards import BoardSpec
from calib.types import ViewObservation


def misordered(obs: ViewObservation, board: BoardSpec) -> ViewObservation:
    """The same corners in snake order: every other row reversed (a mis-ordered
    detection). Reversing ALL rows would not do: for a planar board that is
    the board seen from behind, a valid pose, which no geometry can reject."""
    g = np.asarray(obs.corners).reshape(board.rows, board.cols, 2).copy()
    g[1::2] = g[1::2, ::-1]
    return ViewObservation(obs.name, obs.imagersize, np.ascontiguousarray(g.reshape(-1, 2)), None,
                           "injected:misordered")


def noisy(obs: ViewObservation, sigma_px: float, rng: np.random.Generator) -> ViewObservation:
    """Corners plus isotropic Gaussian noise of sigma_px pixels per axis."""
    c = obs.corners_px + rng.normal(0.0, sigma_px, size=obs.corners_px.shape)
    return ViewObservation(obs.name, obs.imagersize, c, None, f"injected:noise{sigma_px:g}")


def blurred(gray: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur of sigma_px pixels (a badly defocused / moving capture)."""
    return cv2.GaussianBlur(gray, (0, 0), sigma_px)


def zoomed(gray: np.ndarray, factor: float, centre_xy: tuple[float, float]) -> np.ndarray:
    """The image digitally zoomed by ``factor`` about centre_xy (pixels): what a
    camera with factor x the focal length and another principal point sees."""
    cx, cy = centre_xy
    M = np.array([[factor, 0.0, (1 - factor) * cx], [0.0, factor, (1 - factor) * cy]])
    return cv2.warpAffine(gray, M, (gray.shape[1], gray.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


def blur_noise_sigma(blur_sigma_px: float) -> float:
    """Corner noise (px per axis) standing in for a blur too strong to detect:
    a quarter of the blur's sigma (corner localisation degrades with the blur
    width; at sigma 8 px this is 2 px)."""
    return 0.25 * blur_sigma_px


def blurred_view(obs: ViewObservation, gray: np.ndarray, board: BoardSpec, sigma_px: float,
                 rng: np.random.Generator) -> tuple[ViewObservation, str]:
    """A view degraded by blur: the image blurred and detected again, kept if
    its corners moved by at least half of blur_noise_sigma(sigma_px) RMS from
    the original ones; otherwise (not found, or found as well as before: from
    detector v5 on, a board blurred by sigma 8 px at 1280x960 is found on the
    reduced copy and refined to within 0.2 px) the original corners plus
    noise of blur_noise_sigma(sigma_px) stand in. Returns the view and what
    was done ("detected" or "noise")."""
    from calib.detect import detect_view

    o = detect_view(obs.name, blurred(gray, sigma_px), board)
    if o.usable and o.corners is not None and obs.corners is not None and o.corners.shape == obs.corners.shape:
        d = np.asarray(o.corners, np.float64) - np.asarray(obs.corners, np.float64)
        moved = float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
        if moved >= 0.5 * blur_noise_sigma(sigma_px):
            o.detector = f"injected:blur{sigma_px:g}"
            return o, "detected"
    return noisy(obs, blur_noise_sigma(sigma_px), rng), "noise"

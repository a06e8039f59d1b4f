"""Refitting a camera's projection to another lens model, for export
formats that cannot hold the calibrated one (the idea of
``mrcal-convert-lensmodel``, simplified: no re-solve of the calibration
data, a direct fit of the projection over the imager).

The fit samples a grid of pixels over the whole imager, unprojects them
with the source model, and finds the target intrinsics whose projections
of those rays land back on the pixels (least squares, pixels). Rays more
than MAX_THETA_DEG off-axis are skipped for the OPENCV (x/z) targets.
"""
from __future__ import annotations

from dataclasses import dataclass

import mrcal
import numpy as np

from calib.least_squares import levenberg_marquardt
from calib.mono.opencv_fisheye import kb_project

MAX_THETA_DEG = 85.0
GRID = (40, 30)
CHECK_DENSITY = 2


@dataclass
class LensFit:
    """A refitted projection.

    lensmodel: the target ("LENSMODEL_OPENCV4", ..., or "OPENCV_FISHEYE").
    intrinsics: fx fy cx cy + target distortion.
    fit_rms_px, fit_max_px: reprojection disagreement with the source model
        over the imager (a grid 2x denser than the fit's), pixels.
    """

    source: str
    lensmodel: str
    intrinsics: np.ndarray
    fit_rms_px: float
    fit_max_px: float

    def note(self) -> str:
        return (
            f"converted from {self.source} to {self.lensmodel} by calsvc: the target format cannot hold "
            f"{self.source}; projection refitted over the imager (RMS {self.fit_rms_px:.3g} px, "
            f"max {self.fit_max_px:.3g} px)"
        )


def _samples(lensmodel: str, intrinsics: np.ndarray, imagersize: tuple[int, int],
             density: int = 1) -> tuple[np.ndarray, np.ndarray]:
    w, h = imagersize
    qx, qy = np.meshgrid(np.linspace(0, w - 1, density * GRID[0]), np.linspace(0, h - 1, density * GRID[1]))
    q = np.stack((qx.ravel(), qy.ravel()), axis=-1)
    v = mrcal.unproject(q, lensmodel, intrinsics, normalize=True)
    ok = np.isfinite(v).all(axis=1)
    return q[ok], v[ok]


def fit_projection(
    src_lensmodel: str,
    src_intrinsics: np.ndarray,
    imagersize: tuple[int, int],
    target: str,
) -> LensFit:
    """Fit ``target`` (an mrcal LENSMODEL_OPENCV* / LENSMODEL_PINHOLE name,
    or "OPENCV_FISHEYE" for Kannala-Brandt) to the source mrcal model's
    projection over the imager."""
    q, v = _samples(src_lensmodel, np.asarray(src_intrinsics, float), imagersize)
    core = np.asarray(src_intrinsics[:4], dtype=float)
    if target == "OPENCV_FISHEYE":
        x0 = np.concatenate((core, np.zeros(4)))

        def f(x: np.ndarray) -> np.ndarray:
            return (kb_project(v, x) - q).ravel()

        sol = levenberg_marquardt(f, x0, max_nfev=4000)
    else:
        keep = v[:, 2] > np.cos(np.radians(MAX_THETA_DEG))
        q, v = q[keep], v[keep]
        n = mrcal.lensmodel_num_params(target)
        x0 = np.concatenate((core, np.zeros(n - 4)))

        def f(x: np.ndarray) -> np.ndarray:
            return (mrcal.project(v, target, x) - q).ravel()

        def jac(x: np.ndarray) -> np.ndarray:
            _, _, dq_di = mrcal.project(v, target, x, get_gradients=True)
            return dq_di.reshape(-1, x.size)

        sol = levenberg_marquardt(f, x0, jac, max_nfev=4000)
    # the stated error is measured on a grid 2x denser than the fit's (the
    # refit can stray between the points it was fitted on, near the corners)
    qc, vc = _samples(src_lensmodel, np.asarray(src_intrinsics, float), imagersize, CHECK_DENSITY)
    if target != "OPENCV_FISHEYE":
        keep = vc[:, 2] > np.cos(np.radians(MAX_THETA_DEG))
        qc, vc = qc[keep], vc[keep]
    with np.errstate(all="ignore"):
        qt = kb_project(vc, sol.x) if target == "OPENCV_FISHEYE" else mrcal.project(vc, target, sol.x)
    e = np.linalg.norm(qt - qc, axis=1)
    e = np.where(np.isfinite(e), e, np.inf)
    return LensFit(src_lensmodel, target, sol.x, float(np.sqrt(np.mean(e * e))), float(e.max()))
